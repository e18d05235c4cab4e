"""Atomic output folders under faults, signals and real concurrency (issue 25).

``os.replace`` is monkeypatched to fail or to let "another run" act between the two renames;
the signal mask is read at the swap with ``signal.pthread_sigmask``; two real processes
(multiprocessing, fork) write the same folder at once. Every expected outcome follows
from the rules in ``core/atomic.py``'s docstring, not from running the code.
"""

import datetime as dt
import json
import multiprocessing
import os
import signal
import stat
import threading

import pytest

import ehservo
from ehservo.core import atomic
from ehservo.core.atomic import MARKER, OutputFolderError, atomic_output, check_output_dir, marker_generator

_REAL_REPLACE = os.replace


def _write_run(dest, generator="t", files=None):
    with atomic_output(dest, generator=generator) as tmp:
        for name, text in (files or {"a.txt": "old"}).items():
            (tmp / name).write_text(text)


def _files(folder):
    return {p.name: p.read_text() for p in folder.iterdir() if p.name != MARKER}


def _refused(out, generator="t", **kw):
    with pytest.raises(OutputFolderError) as exc:
        check_output_dir(out, generator=generator, **kw)
    return str(exc.value)


# --------------------------------------------------------------------------- what --out may name
@pytest.mark.parametrize("text", ["", "   ", "\t"])
def test_empty_or_all_space_out_is_refused(text):
    assert _refused(text) == "--out: must name a folder (got '')"


def test_current_directory_and_its_parents_are_refused(tmp_path, monkeypatch):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    for out in (".", "..", "../..", str(work), "./"):
        assert _refused(out) == (f"--out: {out} is the current directory or one of its parents; "
                                 f"name a new folder")
    assert check_output_dir("c", generator="t") == work / "c"  # a child of the cwd is fine, absolute
    assert check_output_dir("../sibling", generator="t") == tmp_path / "a" / "sibling"


def test_symlinks_and_files_are_refused_even_with_a_marker(tmp_path):
    real = tmp_path / "real"
    _write_run(real)
    link = tmp_path / "link"
    link.symlink_to(real, target_is_directory=True)
    assert _refused(link) == f"--out: {link} exists and is not a folder; choose another --out"
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "nowhere")
    assert "exists and is not a folder" in _refused(dangling)
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert _refused(afile, option="--report") == f"--report: {afile} exists and is not a folder; choose another --report"


def test_foreign_and_corrupt_markers(tmp_path):
    theirs = tmp_path / "theirs"
    _write_run(theirs, generator="ehservo tune")
    assert _refused(theirs, generator="ehservo simulate") == (
        f"--out: {theirs} holds the output of 'ehservo tune', not 'ehservo simulate'; choose another --out")
    for name, text in [("bad_json", "{not json"), ("a_list", '["ehservo simulate"]'),
                       ("no_generator", '{"ehservo": "1"}'), ("number", '{"generator": 3}')]:
        folder = tmp_path / name
        folder.mkdir()
        (folder / MARKER).write_text(text)
        assert marker_generator(folder) is None
        assert _refused(folder, generator="g") == (
            f"--out: {folder} exists and was not written by g (no {MARKER} marker); "
            f"choose another --out or remove it")
    user = tmp_path / "user"
    user.mkdir()
    (user / "notes.txt").write_text("mine")
    assert "(no .other marker)" in _refused(user, marker=".other")
    unreadable = tmp_path / "dir_marker"
    (unreadable / MARKER).mkdir(parents=True)  # a folder where the marker file should be: OSError
    assert marker_generator(unreadable) is None


def test_empty_folder_and_own_marker_are_accepted(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert check_output_dir(empty, generator="t") == empty
    own = tmp_path / "own"
    (own).mkdir()
    (own / ".m").write_text(json.dumps({"generator": "g"}))
    assert marker_generator(own, ".m") == "g" and marker_generator(own) is None
    assert check_output_dir(own, generator="g", marker=".m") == own
    assert check_output_dir(tmp_path / "new", generator="t") == tmp_path / "new"


def test_nested_new_path_is_created_with_the_marker_and_permissions(tmp_path):
    dest = tmp_path / "x" / "y" / "run"
    old_mask = os.umask(0o027)
    try:
        _write_run(dest, generator="ehservo simulate", files={"m.json": "{}"})
        assert os.umask(0o027) == 0o027  # the umask is left as it was
    finally:
        os.umask(old_mask)
    assert sorted(p.name for p in dest.iterdir()) == [MARKER, "m.json"]
    assert stat.S_IMODE(dest.stat().st_mode) == 0o750  # 0o777 & ~umask, not mkdtemp's 0o700
    marker = json.loads((dest / MARKER).read_text(encoding="utf-8"))
    assert set(marker) == {"generator", "ehservo", "created"}
    assert marker["generator"] == "ehservo simulate" and marker["ehservo"] == ehservo.__version__
    created = dt.datetime.fromisoformat(marker["created"])
    assert created.utcoffset() == dt.timedelta(0) and created.microsecond == 0
    assert abs((dt.datetime.now(dt.timezone.utc) - created).total_seconds()) < 3600
    assert (dest / MARKER).read_text().endswith("}\n")
    assert sorted(p.name for p in dest.parent.iterdir()) == ["run"]


def test_permissions_follow_another_umask(tmp_path):
    old_mask = os.umask(0o002)
    try:
        _write_run(tmp_path / "o")
    finally:
        os.umask(old_mask)
    assert stat.S_IMODE((tmp_path / "o").stat().st_mode) == 0o775


def test_interrupt_inside_the_block_leaves_the_old_folder(tmp_path):
    dest = tmp_path / "o"
    _write_run(dest)
    with pytest.raises(KeyboardInterrupt):
        with atomic_output(dest, generator="t") as tmp:
            (tmp / "a.txt").write_text("new")
            raise KeyboardInterrupt
    assert _files(dest) == {"a.txt": "old"} and sorted(p.name for p in tmp_path.iterdir()) == ["o"]


def test_a_refused_out_creates_nothing(tmp_path):
    user = tmp_path / "deep" / "user"
    user.mkdir(parents=True)
    (user / "notes.txt").write_text("mine")
    with pytest.raises(OutputFolderError):
        with atomic_output(user, generator="t"):
            pytest.fail("the block must not run")
    assert sorted(p.name for p in user.parent.iterdir()) == ["user"]


# --------------------------------------------------------------------------- the swap under faults
def test_swap_renames_aside_inside_the_parent_with_sigint_blocked(tmp_path, monkeypatch):
    dest = tmp_path / "o"
    _write_run(dest)
    calls = []

    def spy(src, dst):
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, [])
        calls.append((os.path.basename(src), os.path.basename(dst), os.path.dirname(dst),
                      signal.SIGINT in mask))
        return _REAL_REPLACE(src, dst)

    monkeypatch.setattr(atomic.os, "replace", spy)
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])
    _write_run(dest, files={"a.txt": "new"})
    assert len(calls) == 2
    (s1, d1, p1, blocked1), (s2, d2, p2, blocked2) = calls
    assert s1 == "o" and d1.startswith(".o.old-") and p1 == str(tmp_path) and blocked1
    assert s2.startswith(".o.partial-") and d2 == "o" and p2 == str(tmp_path) and blocked2
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])  # restored after
    assert _files(dest) == {"a.txt": "new"} and sorted(p.name for p in tmp_path.iterdir()) == ["o"]


def test_sigint_during_the_swap_is_delivered_after_it(tmp_path, monkeypatch):
    dest = tmp_path / "o"
    _write_run(dest)

    def interrupting(src, dst):
        # to this thread (a process-wide signal may go to any other thread that does not block it):
        # blocked here, so held until the mask is restored
        signal.pthread_kill(threading.get_ident(), signal.SIGINT)
        return _REAL_REPLACE(src, dst)

    monkeypatch.setattr(atomic.os, "replace", interrupting)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # a background job ignores it
    try:
        with pytest.raises(KeyboardInterrupt):
            _write_run(dest, files={"a.txt": "new"})
    finally:
        signal.signal(signal.SIGINT, previous)
    assert _files(dest) == {"a.txt": "new"}  # both renames done before the interrupt
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


def test_the_swap_outside_the_main_thread_still_works(tmp_path):
    errors = []

    def run():
        try:
            _write_run(tmp_path / "o", files={"a.txt": "thread"})
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    th = threading.Thread(target=run)
    th.start()
    th.join()
    assert errors == [] and _files(tmp_path / "o") == {"a.txt": "thread"}


def test_a_failing_move_into_place_restores_the_old_folder(tmp_path, monkeypatch):
    dest = tmp_path / "o"
    _write_run(dest)
    calls = []

    def failing(src, dst):
        calls.append(os.path.basename(src))
        if os.path.basename(src).startswith(".o.partial-"):
            raise PermissionError(13, "Permission denied", str(dst))
        return _REAL_REPLACE(src, dst)

    monkeypatch.setattr(atomic.os, "replace", failing)
    with pytest.raises(PermissionError):
        _write_run(dest, files={"a.txt": "new"})
    assert _files(dest) == {"a.txt": "old"}
    assert marker_generator(dest) == "t"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]  # no partial, no old folder left
    assert len([c for c in calls if c.startswith(".o.partial-")]) == 1  # no retry of a plain failure


def test_a_failing_first_move_into_a_new_folder_raises(tmp_path, monkeypatch):
    def failing(src, dst):
        if os.path.basename(src).startswith(".o.partial-"):
            raise OSError(18, "cross-device link")
        return _REAL_REPLACE(src, dst)

    monkeypatch.setattr(atomic.os, "replace", failing)
    with pytest.raises(OSError, match="cross-device"):
        _write_run(tmp_path / "o")
    assert list(tmp_path.iterdir()) == []


def test_a_concurrent_run_finishing_first_is_replaced_after_a_re_check(tmp_path, monkeypatch):
    dest = tmp_path / "o"
    _write_run(dest)
    checks, state = [], {"done": False}
    real_check = atomic.check_output_dir

    def counting_check(out, **kw):
        checks.append(out)
        return real_check(out, **kw)

    def racing(src, dst):
        if os.path.basename(src).startswith(".o.partial-") and not state["done"]:
            state["done"] = True  # the other run moves its folder in first
            other = tmp_path / ".other"
            other.mkdir()
            (other / "a.txt").write_text("other")
            (other / MARKER).write_text(json.dumps({"generator": "t"}))
            _REAL_REPLACE(other, dst)
        return _REAL_REPLACE(src, dst)

    monkeypatch.setattr(atomic, "check_output_dir", counting_check)
    monkeypatch.setattr(atomic.os, "replace", racing)
    _write_run(dest, files={"a.txt": "mine"})
    assert _files(dest) == {"a.txt": "mine"}  # the last to finish wins
    assert len(checks) == 3  # at entry, before the first swap, before the retry
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


def test_a_foreign_folder_appearing_during_the_swap_is_not_overwritten(tmp_path, monkeypatch):
    dest = tmp_path / "o"
    _write_run(dest)

    def racing(src, dst):
        if os.path.basename(src).startswith(".o.partial-") and not os.path.exists(dst):
            os.mkdir(dst)
            with open(os.path.join(dst, "user.txt"), "w") as fh:
                fh.write("user")
        return _REAL_REPLACE(src, dst)

    monkeypatch.setattr(atomic.os, "replace", racing)
    with pytest.raises(OutputFolderError, match="was not written by t"):
        _write_run(dest, files={"a.txt": "mine"})
    assert _files(dest) == {"user.txt": "user"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


def test_a_folder_that_keeps_changing_gives_up_after_20_tries(tmp_path, monkeypatch):
    dest = tmp_path / "o"
    tries = []

    def always_racing(src, dst):
        if os.path.basename(src).startswith(".o.partial-"):
            tries.append(1)
            if not os.path.exists(dst):
                other = tmp_path / f".other{len(tries)}"
                other.mkdir()
                (other / MARKER).write_text(json.dumps({"generator": "t"}))
                _REAL_REPLACE(other, dst)
        return _REAL_REPLACE(src, dst)

    monkeypatch.setattr(atomic.os, "replace", always_racing)
    with pytest.raises(OutputFolderError) as exc:
        _write_run(dest)
    assert str(exc.value) == f"--out: {dest} keeps changing under concurrent runs; try again"
    assert len(tries) == 20
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


def test_the_old_folder_vanishing_before_the_first_rename(tmp_path, monkeypatch):
    dest = tmp_path / "o"
    _write_run(dest)

    def vanishing(src, dst):
        if os.path.basename(src) == "o" and os.path.basename(dst).startswith(".o.old-"):
            _REAL_REPLACE(src, tmp_path / "elsewhere")  # a concurrent run moved it first
            raise FileNotFoundError(2, "No such file or directory", src)
        return _REAL_REPLACE(src, dst)

    monkeypatch.setattr(atomic.os, "replace", vanishing)
    _write_run(dest, files={"a.txt": "new"})
    assert _files(dest) == {"a.txt": "new"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["elsewhere", "o"]  # no .o.old-* left


# --------------------------------------------------------------------------- two real processes
def _writer(dest, tag, barrier, rounds, queue):
    try:
        for _ in range(rounds):
            barrier.wait(timeout=30)
            with atomic_output(dest, generator="t") as tmp:
                for k in range(20):
                    (tmp / f"f{k}.txt").write_text(tag)
        queue.put((tag, "ok"))
    except BaseException as exc:  # reported to the parent; the other writer stops at once
        barrier.abort()
        queue.put((tag, f"{type(exc).__name__}: {exc}"))


def test_two_processes_writing_one_out_never_mix(tmp_path):
    ctx = multiprocessing.get_context("fork")
    dest = tmp_path / "o"
    barrier, queue = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=_writer, args=(dest, tag, barrier, 8, queue)) for tag in ("A", "B")]
    for p in procs:
        p.start()
    results = dict(queue.get(timeout=120) for _ in procs)
    for p in procs:
        p.join(timeout=60)
    assert results == {"A": "ok", "B": "ok"}
    contents = _files(dest)
    assert set(contents) == {f"f{k}.txt" for k in range(20)}
    assert len(set(contents.values())) == 1  # one run's files, never a mix
    assert marker_generator(dest) == "t"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


def test_the_old_folder_vanishing_and_then_a_failing_move_raises_that_failure(tmp_path, monkeypatch):
    dest = tmp_path / "o"
    _write_run(dest)

    def vanishing_then_failing(src, dst):
        if os.path.basename(src) == "o":
            _REAL_REPLACE(src, tmp_path / "elsewhere")
            raise FileNotFoundError(2, "No such file or directory", src)
        if os.path.basename(src).startswith(".o.partial-"):
            raise PermissionError(13, "Permission denied", dst)
        return _REAL_REPLACE(src, dst)

    monkeypatch.setattr(atomic.os, "replace", vanishing_then_failing)
    with pytest.raises(PermissionError):
        _write_run(dest, files={"a.txt": "new"})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["elsewhere"]


def test_an_old_or_partial_folder_that_cannot_be_removed_fails_nothing(tmp_path, monkeypatch):
    """Removing the renamed-aside folder (or a partial one) is best effort: a failure is ignored."""
    dest = tmp_path / "o"
    _write_run(dest)
    real_rmtree = atomic.shutil.rmtree
    removed = []

    def stubborn(path, ignore_errors=False, **kw):
        if not ignore_errors:
            raise OSError(16, "Device or resource busy", str(path))
        removed.append(os.path.basename(path))
        real_rmtree(path, ignore_errors=True)

    monkeypatch.setattr(atomic.shutil, "rmtree", stubborn)
    _write_run(dest, files={"a.txt": "new"})
    assert _files(dest) == {"a.txt": "new"} and removed[0].startswith(".o.old-")
    with pytest.raises(RuntimeError, match="half-way"):
        with atomic_output(dest, generator="t") as tmp:
            (tmp / "a.txt").write_text("newer")
            raise RuntimeError("half-way")
    assert _files(dest) == {"a.txt": "new"} and removed[-1].startswith(".o.partial-")


def test_a_stubborn_old_folder_after_a_concurrent_finish_fails_nothing(tmp_path, monkeypatch):
    dest = tmp_path / "o"
    _write_run(dest)
    state = {"done": False}

    def racing(src, dst):
        if os.path.basename(src).startswith(".o.partial-") and not state["done"]:
            state["done"] = True
            other = tmp_path / ".other"
            other.mkdir()
            (other / MARKER).write_text(json.dumps({"generator": "t"}))
            _REAL_REPLACE(other, dst)
        return _REAL_REPLACE(src, dst)

    real_rmtree = atomic.shutil.rmtree

    def stubborn(path, ignore_errors=False, **kw):
        if not ignore_errors:
            raise OSError(16, "Device or resource busy", str(path))
        real_rmtree(path, ignore_errors=True)

    monkeypatch.setattr(atomic.os, "replace", racing)
    monkeypatch.setattr(atomic.shutil, "rmtree", stubborn)
    _write_run(dest, files={"a.txt": "mine"})
    assert _files(dest) == {"a.txt": "mine"} and sorted(p.name for p in tmp_path.iterdir()) == ["o"]
