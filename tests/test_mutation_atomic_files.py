"""Atomic outputs: the siblings' names, stale siblings, the parents' probe and single files (issue 25).

The second half of ``core/atomic.py``'s guard (``tests/test_mutation_atomic.py`` holds the swap):
the partial sibling's name (long and non-UTF-8 names, the hash computed here with hashlib), which
siblings ``remove_stale`` removes (dead, alive, PID 0 and 1, symlinks, files, an order of the
folder listing where the stale entry comes last), the probe of the output's parent (permissions,
a read-only file system), and ``atomic_file`` / ``check_output_file`` (the mark on the first line,
the exact messages, permissions from the umask). The expected values follow from the rules of
``core/atomic.py``'s docstring and from the standard library, not from running the code.
"""

import errno
import hashlib
import os
import signal
import stat

import pytest

import ehservo
from ehservo.core import atomic
from ehservo.core.atomic import (OutputFolderError, atomic_file, atomic_output, check_output_dir,
                                 check_output_file, file_mark, partial_prefix, remove_stale)

_VERSION = ehservo.__version__


def _dead_pid() -> int:
    """The PID of a child that has exited and been reaped (gone)."""
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    os.waitpid(pid, 0)
    return pid


def _sorted_scandir(monkeypatch, reverse=False):
    """Make ``remove_stale`` see the folder's entries in name order (a listing's order is the file
    system's): the entries it must skip can then be put before the one it must remove."""
    real = os.scandir

    def listing(path=None):
        if isinstance(path, int) or path is None:  # shutil.rmtree's own listings (by descriptor)
            return real(path) if path is not None else real()
        with real(path) as it:
            return sorted(it, key=lambda e: e.name, reverse=reverse)

    monkeypatch.setattr(atomic.os, "scandir", listing)


# --------------------------------------------------------------------------- the siblings' names
def test_a_name_of_100_bytes_is_kept_whole_and_one_of_101_is_cut_and_hashed(tmp_path):
    whole = "n" * 100
    assert partial_prefix(tmp_path / whole) == f".{whole}.partial-"
    assert partial_prefix(tmp_path / whole, "old") == f".{whole}.old-"
    long = "abcdefghij" * 10 + "k"  # 101 bytes
    digest = hashlib.sha1(long.encode()).hexdigest()
    assert partial_prefix(tmp_path / long) == f".{long[:80]}~{digest[:10]}.partial-"
    assert len(digest[:10]) == 10 and long[:80] == "abcdefghij" * 8


def test_a_long_name_is_cut_at_80_bytes_not_inside_a_character(tmp_path):
    name = "a" * 79 + "é" * 20  # byte 80 is the first of the two bytes of an é: dropped whole
    assert len(name.encode()) == 119
    digest = hashlib.sha1(name.encode()).hexdigest()[:10]
    assert partial_prefix(tmp_path / name) == f".{'a' * 79}~{digest}.partial-"


def test_a_name_of_non_utf8_bytes_gets_a_partial_sibling_and_is_written(tmp_path):
    short = os.fsdecode(b"\xffrun")  # what a shell passes for a Latin-1 name: a str with a surrogate
    assert partial_prefix(tmp_path / short) == f".{short}.partial-"
    with atomic_output(tmp_path / short, generator="g") as tmp:
        assert os.fsencode(tmp.name).startswith(b".\xffrun.partial-")
        (tmp / "a.txt").write_text("1")
    assert os.listdir(os.fsencode(tmp_path)) == [b"\xffrun"]
    long_bytes = b"\xff" * 50 + b"x" * 60  # 110 bytes: hashed over the raw bytes
    long = os.fsdecode(long_bytes)
    digest = hashlib.sha1(long_bytes).hexdigest()[:10]
    assert partial_prefix(tmp_path / long) == f".{'x' * 30}~{digest}.partial-"  # the 80 kept bytes' valid part
    with atomic_output(tmp_path / long, generator="g") as tmp:
        (tmp / "a.txt").write_text("2")
    assert sorted(os.listdir(os.fsencode(tmp_path))) == sorted([b"\xffrun", long_bytes])


# --------------------------------------------------------------------------- which processes are gone
def _pending(pid: int) -> tuple[int, int]:
    """The signals pending for ``pid`` (thread and process masks, /proc/PID/status)."""
    with open(f"/proc/{pid}/status", encoding="ascii") as fh:
        fields = dict(line.split(":", 1) for line in fh.read().splitlines() if ":" in line)
    return int(fields["SigPnd"], 16), int(fields["ShdPnd"], 16)


@pytest.fixture
def live_pid():
    """A live child that holds every signal back (one sent to it stays pending, readable in /proc)."""
    ready_r, ready_w = os.pipe()
    go_r, go_w = os.pipe()
    pid = os.fork()
    if pid == 0:
        try:
            signal.pthread_sigmask(signal.SIG_BLOCK, set(signal.Signals) - {signal.SIGKILL, signal.SIGSTOP})
            os.write(ready_w, b"1")
            os.read(go_r, 1)
        finally:
            os._exit(0)
    try:
        assert os.read(ready_r, 1) == b"1"
        yield pid
    finally:
        os.write(go_w, b"x")
        os.waitpid(pid, 0)
        for fd in (ready_r, ready_w, go_r, go_w):
            os.close(fd)


def test_probing_a_live_process_sends_it_no_signal(live_pid):
    assert atomic._pid_alive(live_pid) is True
    assert _pending(live_pid) == (0, 0)  # kill(pid, 0) only asks; no signal is queued


def test_dead_zero_and_negative_pids_are_gone():
    assert atomic._pid_alive(_dead_pid()) is False
    assert atomic._pid_alive(0) is False  # kill(0, 0) would ask the whole process group: never "alive"
    assert atomic._pid_alive(-5) is False


def test_init_is_alive(monkeypatch):
    asked = []
    monkeypatch.setattr(atomic.os, "kill", lambda pid, sig: asked.append((pid, sig)))  # never signal init itself
    assert atomic._pid_alive(1) is True and asked == [(1, 0)]


@pytest.mark.parametrize("error, alive", [(PermissionError(errno.EPERM, "not permitted"), True),
                                          (OSError(errno.EINVAL, "invalid"), True),
                                          (ProcessLookupError(errno.ESRCH, "no such process"), False)])
def test_a_process_that_cannot_be_probed_counts_as_alive(monkeypatch, error, alive):
    def refusing(pid, sig):
        raise error

    monkeypatch.setattr(atomic.os, "kill", refusing)
    assert atomic._pid_alive(4242) is alive  # another user's process (EPERM) is alive: never remove its files


# --------------------------------------------------------------------------- stale siblings
def test_stale_siblings_of_dead_runs_are_removed_after_the_ones_to_keep(tmp_path, monkeypatch, live_pid):
    dead = _dead_pid()
    keep = [tmp_path / ".aaa", tmp_path / f".other.partial-{dead}-x",  # not this output's
            tmp_path / f".out.old-{live_pid}-abc",  # a live process's
            tmp_path / ".out.old-notapid-abc"]
    stale_dir = tmp_path / f".out.old-{dead}-abc-def"
    stale_file = tmp_path / f".out.partial-{dead}-qrs"  # atomic_file's partial is a file
    for folder in keep + [stale_dir]:
        folder.mkdir()
        (folder / "x").write_text("1")
    stale_file.write_text("half")
    (tmp_path / "out").mkdir()
    _sorted_scandir(monkeypatch)  # the ones to keep come first in the listing
    assert sorted(remove_stale(tmp_path / "out")) == sorted([stale_dir, stale_file])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["out", *(p.name for p in keep)])
    assert remove_stale(tmp_path / "out") == []


def test_stale_removal_is_the_same_in_the_reverse_listing_order(tmp_path, monkeypatch):
    dead = _dead_pid()
    stale = tmp_path / f".out.partial-{dead}-a"
    stale.mkdir()
    (tmp_path / ".aaa").mkdir()
    _sorted_scandir(monkeypatch, reverse=True)
    assert remove_stale(tmp_path / "out") == [stale]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".aaa"]


def test_a_pid_zero_sibling_is_stale(tmp_path):
    zero = tmp_path / ".out.partial-0-a"
    zero.mkdir()
    assert remove_stale(tmp_path / "out") == [zero] and not zero.exists()


def test_a_stale_symlink_is_unlinked_not_followed(tmp_path):
    target = tmp_path / "precious"
    target.mkdir()
    (target / "keep.txt").write_text("mine")
    link = tmp_path / f".out.partial-{_dead_pid()}-a"
    link.symlink_to(target, target_is_directory=True)
    assert remove_stale(tmp_path / "out") == [link]
    assert not os.path.lexists(link) and (target / "keep.txt").read_text() == "mine"


def test_a_stale_folder_that_cannot_be_removed_fails_nothing(tmp_path, monkeypatch):
    stale = tmp_path / f".out.old-{_dead_pid()}-a"
    stale.mkdir()
    real = atomic.shutil.rmtree

    def stubborn(path, ignore_errors=False, **kw):
        if not ignore_errors:
            raise OSError(errno.EBUSY, "Device or resource busy", str(path))
        real(path, ignore_errors=True)

    monkeypatch.setattr(atomic.shutil, "rmtree", stubborn)
    assert remove_stale(tmp_path / "out") == [stale]


def test_a_stale_file_that_cannot_be_removed_fails_nothing(tmp_path, monkeypatch):
    stale = tmp_path / f".out.partial-{_dead_pid()}-a"
    stale.write_text("half")

    def refusing(self, *a, **kw):
        raise PermissionError(errno.EACCES, "Permission denied", str(self))

    monkeypatch.setattr(atomic.Path, "unlink", refusing)
    assert remove_stale(tmp_path / "out") == [stale] and stale.exists()


def test_remove_stale_of_a_missing_parent_is_nothing(tmp_path):
    assert remove_stale(tmp_path / "missing" / "out") == []


# --------------------------------------------------------------------------- the output's parents
def test_an_output_under_a_file_or_a_dangling_symlink_is_refused(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    out = afile / "sub" / "run"
    with pytest.raises(OutputFolderError) as exc:
        check_output_dir(out, generator="g")
    assert str(exc.value) == f"--out: {out}: {afile} is a file, not a folder; choose another --out"
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "nowhere")
    with pytest.raises(OutputFolderError) as exc:
        check_output_file(dangling / "cmd.csv", generator="g", option="--file")
    assert str(exc.value) == (f"--file: {dangling / 'cmd.csv'}: {dangling} is a file, not a folder; "
                              f"choose another --file")


def test_a_parent_without_write_permission_is_refused(tmp_path, monkeypatch):
    asked = []

    def access(path, mode):  # as if the user may read the folder but not write it (root may write anywhere)
        asked.append(mode)
        return not mode & os.W_OK

    monkeypatch.setattr(atomic.os, "access", access)
    out = tmp_path / "new" / "run"
    with pytest.raises(OutputFolderError) as exc:
        check_output_dir(out, generator="g")
    assert str(exc.value) == (f"--out: {out}: cannot create anything in {tmp_path} (no permission to write); "
                              f"choose another --out")
    assert asked == [os.W_OK | os.X_OK]


@pytest.mark.parametrize("error, shown", [(OSError(errno.EROFS, "Read-only file system"), "Read-only file system"),
                                          (OSError("no errno here"), "no errno here")])
def test_a_parent_where_nothing_can_be_created_is_refused_with_the_reason(tmp_path, monkeypatch, error, shown):
    def failing(*a, **kw):
        raise error

    monkeypatch.setattr(atomic.tempfile, "mkdtemp", failing)
    with pytest.raises(OutputFolderError) as exc:
        check_output_file(tmp_path / "cmd.csv", generator="g")
    assert str(exc.value) == (f"--out: {tmp_path / 'cmd.csv'}: cannot create anything in {tmp_path} ({shown}); "
                              f"choose another --out")


def test_the_probe_is_a_hidden_folder_in_the_nearest_existing_parent_and_is_removed(tmp_path, monkeypatch):
    real = atomic.tempfile.mkdtemp
    made = []

    def spy(*a, **kw):
        path = real(*a, **kw)
        made.append((kw.get("prefix"), kw.get("dir"), signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, [])))
        return path

    monkeypatch.setattr(atomic.tempfile, "mkdtemp", spy)
    check_output_dir(tmp_path / "a" / "b" / "run", generator="g")
    assert made == [(".ehservo-probe-", tmp_path, True)]  # SIGINT held: a Ctrl-C cannot leave it behind
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- single files
def _marked(path, generator="g", rest="\nt,r\n"):
    path.write_text(file_mark(generator) + rest, encoding="utf-8")


def test_the_file_mark_names_generator_and_version():
    assert file_mark("ehservo excite") == f"# written by ehservo excite {_VERSION}"


@pytest.mark.parametrize("first", [f"# written by ehservo excite {_VERSION}",
                                   f"# written by ehservo excite {_VERSION}: a chirp, 10 s",
                                   f"\ufeff# written by ehservo excite 0.1: older version: still ours",
                                   "   # written by ehservo excite 9   "])
def test_a_file_with_our_mark_is_accepted(tmp_path, first):
    out = tmp_path / "cmd.csv"
    out.write_text(first + "\nt,r\n0,0\n", encoding="utf-8")
    assert check_output_file(out, generator="ehservo excite") == out


@pytest.mark.parametrize("first", ["t,r", "# written by", "# written by ehservo", "XX# written by ehservo excite 1",
                                   "#written by ehservo excite 1"])
def test_a_file_without_our_mark_is_refused(tmp_path, first):
    out = tmp_path / "cmd.csv"
    out.write_text(first + "\n0,0\n", encoding="utf-8")
    with pytest.raises(OutputFolderError) as exc:
        check_output_file(out, generator="ehservo excite")
    assert str(exc.value) == (f"--out: {out} exists and was not written by ehservo excite (its first line is not "
                              f"'# written by ehservo excite ...'); choose another --out or remove it")


def test_another_generators_mark_is_refused_naming_it(tmp_path):
    out = tmp_path / "cmd.csv"
    _marked(out, "ehservo simulate")
    with pytest.raises(OutputFolderError) as exc:
        check_output_file(out, generator="ehservo excite", option="--cmd")
    assert str(exc.value) == (f"--cmd: {out} was written by 'ehservo simulate', not 'ehservo excite'; "
                              f"choose another --cmd")


def test_the_mark_is_read_from_the_first_512_bytes_only(tmp_path):
    name = "g" * 498
    out = tmp_path / "cmd.csv"
    out.write_text(f"# written by {name} 1\n", encoding="utf-8")  # 513 bytes before the newline
    assert len(f"# written by {name} 1".encode()) == 513
    with pytest.raises(OutputFolderError, match="was not written by"):
        check_output_file(out, generator=name)  # the first 512 bytes end on the space: no version
    out.write_text(f"# written by {name[:-1]} 1\n", encoding="utf-8")  # 512 bytes
    assert check_output_file(out, generator=name[:-1]) == out


def test_a_first_line_of_invalid_utf8_is_refused_not_a_crash(tmp_path):
    out = tmp_path / "cmd.csv"
    out.write_bytes(b"\xff\xfe# written by g 1\n")
    with pytest.raises(OutputFolderError, match="was not written by g"):
        check_output_file(out, generator="g")
    out.write_bytes(b"# written by g\xff 1\n")  # the bad byte replaced (U+FFFD), so the name is not g
    with pytest.raises(OutputFolderError, match=r"was written by 'g\ufffd', not 'g'"):
        check_output_file(out, generator="g")


def test_empty_and_one_byte_files(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_bytes(b"")
    assert check_output_file(empty, generator="g") == empty  # nothing to lose
    one = tmp_path / "one.csv"
    one.write_bytes(b"x")
    with pytest.raises(OutputFolderError, match="was not written by g"):
        check_output_file(one, generator="g")


@pytest.mark.parametrize("text", ["", "  "])
def test_an_empty_file_name_is_refused(text):
    with pytest.raises(OutputFolderError) as exc:
        check_output_file(text, generator="g")
    assert str(exc.value) == "--out: must name a file (got '')"


def test_folders_and_a_trailing_slash_are_refused(tmp_path):
    folder = tmp_path / "dir"
    folder.mkdir()
    with pytest.raises(OutputFolderError) as exc:
        check_output_file(folder, generator="g")
    assert str(exc.value) == f"--out: {folder} is a folder; name a file, e.g. {folder / 'cmd.csv'}"
    new = f"{tmp_path}/new/"  # not there yet: the slash alone says folder
    with pytest.raises(OutputFolderError) as exc:
        check_output_file(new, generator="g", option="-o")
    assert str(exc.value) == f"-o: {new} is a folder; name a file, e.g. {tmp_path / 'new' / 'cmd.csv'}"
    assert not (tmp_path / "new").exists()


def test_a_symlinked_file_is_refused_even_with_our_mark(tmp_path):
    real = tmp_path / "real.csv"
    _marked(real)
    link = tmp_path / "link.csv"
    link.symlink_to(real)
    with pytest.raises(OutputFolderError) as exc:
        check_output_file(link, generator="g")
    assert str(exc.value) == f"--out: {link} is a symlink; choose another --out"


def test_atomic_file_into_a_nested_new_folder_with_permissions_from_the_umask(tmp_path):
    dest = tmp_path / "a" / "b" / "cmd.csv"
    old = os.umask(0o022)
    try:
        with atomic_file(dest, generator="g") as tmp:
            assert tmp.parent == dest.parent and tmp.name.startswith(f".cmd.csv.partial-{os.getpid()}-")
            assert not dest.exists()
            _marked(tmp)
        assert stat.S_IMODE(dest.stat().st_mode) == 0o644  # 0o666 & ~umask, not mkstemp's 0o600
        os.umask(0o077)
        with atomic_file(dest, generator="g") as tmp:  # the parent exists now: written over our own file
            _marked(tmp, rest="\nnew\n")
        assert stat.S_IMODE(dest.stat().st_mode) == 0o600
    finally:
        os.umask(old)
    assert dest.read_text().endswith("\nnew\n") and os.listdir(dest.parent) == ["cmd.csv"]


def test_atomic_file_refuses_a_file_without_the_mark_and_leaves_the_old_one(tmp_path):
    dest = tmp_path / "cmd.csv"
    _marked(dest, rest="\nold\n")
    with pytest.raises(RuntimeError) as exc:
        with atomic_file(dest, generator="g") as tmp:
            tmp.write_text("t,r\n")
            name = tmp
    assert str(exc.value) == f"atomic_file: {name} does not start with '# written by g {_VERSION}'"
    assert dest.read_text().endswith("\nold\n") and os.listdir(tmp_path) == ["cmd.csv"]


def test_atomic_file_checks_with_its_option(tmp_path):
    folder = tmp_path / "dir"
    folder.mkdir()
    with pytest.raises(OutputFolderError) as exc:
        with atomic_file(folder, generator="g"):
            pytest.fail("the block must not run")
    assert str(exc.value).startswith(f"--out: {folder} is a folder")
    with pytest.raises(OutputFolderError) as exc:
        with atomic_file(folder, generator="g", option="--signal"):
            pytest.fail("the block must not run")
    assert str(exc.value).startswith(f"--signal: {folder} is a folder")


def test_a_file_replaced_by_a_user_file_during_the_block_is_not_overwritten(tmp_path):
    dest = tmp_path / "cmd.csv"
    with pytest.raises(OutputFolderError, match="was not written by g"):
        with atomic_file(dest, generator="g") as tmp:
            _marked(tmp)
            dest.write_text("the user's own file\n")  # appears while the file is being written
    assert dest.read_text() == "the user's own file\n" and os.listdir(tmp_path) == ["cmd.csv"]
