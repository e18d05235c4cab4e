# Builds the exported controller (double and float) and checks it against ehservo.
#   make          libehservo_controller.a (double), libehservo_controller_float.a (float)
#   make check    replays golden.txt: double bitwise equal, float within FLOAT_TOL V
CC        ?= cc
CFLAGS    ?= -std=c99 -Wall -Werror -O2
CFLAGS    += -ffp-contract=off
FLOAT_TOL ?= @FLOAT_TOL@

all: libehservo_controller.a libehservo_controller_float.a

ehservo_controller.o: ehservo_controller.c ehservo_controller.h ehs_kernels.h ehs_layout.h
	$(CC) $(CFLAGS) -c -o $@ ehservo_controller.c
ehservo_controller_float.o: ehservo_controller.c ehservo_controller.h ehs_kernels.h ehs_layout.h
	$(CC) $(CFLAGS) -DEHS_REAL_FLOAT -c -o $@ ehservo_controller.c
lib%.a: %.o
	ar rcs $@ $<
ehs_check: ehs_check.c libehservo_controller.a
	$(CC) $(CFLAGS) -o $@ ehs_check.c libehservo_controller.a -lm
ehs_check_float: ehs_check.c libehservo_controller_float.a
	$(CC) $(CFLAGS) -DEHS_REAL_FLOAT -o $@ ehs_check.c libehservo_controller_float.a -lm

check: ehs_check ehs_check_float
	./ehs_check golden.txt 0
	./ehs_check_float golden.txt $(FLOAT_TOL)

clean:
	rm -f *.o *.a ehs_check ehs_check_float

.PHONY: all check clean
