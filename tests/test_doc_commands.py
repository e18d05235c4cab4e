"""Every shell command of README.md and docs/*.md, checked as written (issue 24 item 8).

Which lines are commands (:func:`doc_commands`):

* every line of a fenced block marked ``bash``, ``sh``, ``shell`` or ``console`` (a
  leading ``$ `` is dropped, ``\\`` continues a line, ``#`` starts a comment);
* in an unmarked fenced block or an indented (4-space) code block, the lines that start
  with ``ehservo``, ``python``, ``pip`` or ``.venv/bin/``.

Blocks marked otherwise (``text`` for a synopsis such as ``ehservo excite --kind
chirp|prbs|multisine ...``, ``toml``, ``python``) hold no commands.

How each command is checked, in the order of its file, in one temporary folder per file
(``tests``, ``scripts``, ``benchmarks``, ``src`` and ``docs`` linked into it, since the docs
say "from the repository root"):

* every ``ehservo`` invocation is parsed against the click command tree
  (``make_context``: the subcommand, every option and every typed value);
* the cheap ones (``simulate`` on a built-in plant, ``excite``, ``params``, shell one-liners
  such as ``printf ... > file``, ``python tests/rigplant.py``, ``scripts/mutation.py --list``)
  then run as written, through ``bash`` with the venv first on ``PATH``, and must exit 0;
* the expensive ones (``reproduce``, ``tune``, ``robustness``, ``identify``, ``export``, a
  run on an FMU plant) run in this process with the work itself replaced by a stop
  (:data:`_STOPS`): every check the command makes before it starts work (names, units,
  ranges, files, sizes) must pass, and the command must reach its work;
* a ``python SCRIPT`` that is not cheap: the script exists and its ``--help`` lists every
  option used.

Inputs that an expensive command would have written for a later one, and the user's own
files a doc refers to (``my-cases.toml``, ``rig.toml``), are stand-ins (:data:`_STAND_INS`),
made only when the file is missing.

Commands that cannot run in a test at all, with the reason, are :data:`ALLOWED`.
"""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import click
import pytest

from ehservo.cli import app, main

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

_SHELL = {"bash", "sh", "shell", "console"}
_PREFIX = re.compile(r"^(ehservo|python3?|pip|\.venv/bin/)")
_FENCE = re.compile(r"^\s*(```+|~~~+)\s*([\w+-]*)")

#: programs that cannot run inside a test, and why (matched against the start of a command segment)
ALLOWED: dict[str, str] = {
    "python3 -m venv": "creates a virtual environment and installs into it: network and minutes (.ci/run does it)",
    "pip install": "installs packages from the network (.ci/run installs the test extras)",
    ".venv/bin/pip install": "installs packages from the network (.ci/run installs the test extras)",
    ".venv/bin/pytest": "the test suite itself",
    "python -m pytest": "the test suite itself",
    "cp ": "docs/reproduce.md's maintainer step copies a retuned tuned.toml over the packaged one",
}

#: ehservo subcommands cheap enough to run as written (on a built-in plant)
_CHEAP = {"simulate", "excite", "params"}
#: python scripts cheap enough to run as written (argument lists as in the docs)
_CHEAP_SCRIPTS = {("scripts/mutation.py", "--list"), ("tests/rigplant.py", None)}


@dataclass(frozen=True)
class DocCommand:
    """One command line of a doc (continuations joined)."""

    path: Path
    line: int
    text: str

    @property
    def where(self) -> str:
        name = self.path.relative_to(ROOT) if self.path.is_relative_to(ROOT) else self.path.name
        return f"{name}:{self.line}"

    def segments(self) -> list[list[str]]:
        """The command's programs, split at ``&&`` (shell words, comments dropped)."""
        lex = shlex.shlex(self.text.replace("\\\n", " "), posix=True, punctuation_chars="&|;<>")
        lex.whitespace_split = True
        lex.commenters = "#"
        out: list[list[str]] = [[]]
        for word in lex:
            if word == "&&":
                out.append([])
            else:
                out[-1].append(word)
        return [s for s in out if s]


def _block_commands(path: Path, first: int, block: list[str], every_line: bool) -> list[DocCommand]:
    out: list[DocCommand] = []
    pending: list[str] = []
    start = 0
    for k, raw in enumerate(block):
        line = raw.rstrip()
        if pending:
            pending.append(line)
        else:
            text = line.strip()
            text = text[2:] if text.startswith("$ ") else text
            if not text or text.startswith("#") or not (every_line or _PREFIX.match(text)):
                continue
            pending, start = [text], first + k
        if not line.endswith("\\"):
            out.append(DocCommand(path, start, "\n".join(pending)))
            pending = []
    return out


def doc_commands(path: Path) -> list[DocCommand]:
    """The shell commands of one Markdown file, in order (see the module docstring)."""
    lines = path.read_text(encoding="utf-8").split("\n")
    out: list[DocCommand] = []
    fence: str | None = None
    lang, block, first = "", [], 0
    indented: list[str] = []
    ind_first, prev_blank = 0, True
    for n, line in enumerate(lines, 1):
        if fence is None:
            m = _FENCE.match(line)
            if m:
                if indented:
                    out += _block_commands(path, ind_first, indented, False)
                    indented = []
                fence, lang, block, first = m.group(1), m.group(2).lower(), [], n + 1
                continue
            if line.startswith("    ") and (prev_blank or indented):
                ind_first = ind_first if indented else n
                indented.append(line[4:])
                continue
            if indented:
                out += _block_commands(path, ind_first, indented, False)
                indented = []
            prev_blank = not line.strip()
        elif line.strip().startswith(fence):
            if lang in _SHELL or lang == "":
                out += _block_commands(path, first, block, lang in _SHELL)
            fence = None
        else:
            block.append(line)
    if indented:
        out += _block_commands(path, ind_first, indented, False)
    return out


# --------------------------------------------------------------------------- parsing against click
_ASSIGNMENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*=")


def _program(words: list[str]) -> list[str]:
    """The words from the program on: leading ``NAME=value`` environment assignments dropped
    (``NUMBA_DISABLE_JIT=1 python scripts/mutation.py ...`` runs python, not a one-liner)."""
    k = 0
    while k < len(words) and _ASSIGNMENT.match(words[k]):
        k += 1
    return words[k:]


def _ehservo_args(words: list[str]) -> list[str] | None:
    """The arguments of an ``ehservo`` invocation, or None for another program."""
    words = _program(words)
    if words and Path(words[0]).name == "ehservo":
        return words[1:]
    return None


def parse_cli(args: list[str]) -> click.Context:
    """``make_context`` down the command tree: a misspelt subcommand, an unknown option or a
    badly typed value raises ``click.UsageError``."""
    ctx = app.make_context("ehservo", list(args))
    cmd: click.Command = app
    while isinstance(cmd, click.Group):
        protected = vars(ctx).get("_protected_args")  # click >= 8.2; before, protected_args
        protected = ctx.protected_args if protected is None else protected
        name, sub, rest = cmd.resolve_command(ctx, [*protected, *ctx.args])
        ctx = sub.make_context(name, rest, parent=ctx)
        cmd = sub
    return ctx


def _subcommand(ctx: click.Context) -> str:
    names = []
    while ctx.parent is not None:
        names.append(ctx.info_name)
        ctx = ctx.parent
    return " ".join(reversed(names))


# --------------------------------------------------------------------------- stops and stand-ins
class _Stop(BaseException):
    """Raised where an expensive command's work would start (passes every ``except Exception``)."""


def _stop(*_args, **_kwargs):
    raise _Stop


@contextlib.contextmanager
def _no_workers(*_args, **_kwargs):
    yield None


#: where each expensive command's work starts (every check of its inputs comes before)
_STOPS = {
    "ehservo.robust.executor.DaskExecutor": _stop,        # robustness, tune --vary: the cluster starts
    "ehservo.cli.tune._search": _stop,                    # tune: the optimiser
    "ehservo.cli.identify._run_ladder": _stop,            # identify: the fits
    "ehservo.study.workers.report_workers": _no_workers,  # reproduce: no worker processes ...
    "ehservo.study.report.reproduce": _stop,              # ... and the study
    "ehservo.cli.reproduce._retune": _stop,               # reproduce --retune: the tuning
    "ehservo.export.fmu.write_fmu": _stop,                # export: the C compiler
    "ehservo.export.controller.export_controller": _stop,
    "ehservo.cli.fmu_run.simulate_fmu": _stop,            # simulate on an FMU plant: fmpy's loop
}

_RIG_TOML = ("# the rig of docs/identify.md's worked example (its comment gives the values)\n"
             "[plant]\nbeta_e = 8.5e8\nmt = 31.0\nKsv = 0.0052\nBp = 550.0\n\n"
             "[bench]\ncoulomb_force = 140.0\nstatic_force = 182.0\n")
_IDENTIFIED = "[plant]\nbeta_e = 8.6e8\nmt = 31.4\nBp = 571.0\nKsv = 0.00518\n\n[bench]\ncoulomb_force = 120.0\n"
_UNCERTAINTY = '[uncertainty]\nbeta_e = "8.37e8..8.81e8Pa"\nmt = "30.4..32.5kg"\ncoulomb_force = "110..125N"\n'
#: ``ehservo tune --controller dsvsc --params ID/identified.toml``'s output: the bench it was tuned on
_TUNED_ON_IDENTIFIED = '[controller]\nkind = "dsvsc"\n\n' + _IDENTIFIED


def _run(cmd: str, cwd: Path) -> None:
    done = subprocess.run(["bash", "-c", cmd], cwd=cwd, env=_env(), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"stand-in {cmd!r}: {done.stderr[-2000:]}"


def _record(cwd: Path, name: str, seed: int) -> None:
    """A closed-loop rig record: docs/identify.md's rig (tests/rigplant.py) on a planned reference."""
    _run(f"ehservo excite --kind multisine --amp 12mm --band 0.3..8Hz --duration 2s --out _ref-{seed}.csv && "
         f"python tests/rigplant.py --reference _ref-{seed}.csv --seed {seed} --out {name}", cwd)


#: files a later command reads that an earlier one (checked, not run) or the user would write
_STAND_INS = {
    "my-cases.toml": lambda cwd, p: shutil.copy(DATA / "reproduce_small.toml", p),
    "my-study.toml": lambda cwd, p: shutil.copy(DATA / "reproduce_small.toml", p),
    "T/tuned.toml": lambda cwd, p: shutil.copy(DATA / "reproduce_tuned_smc.toml", p),
    "DIR/tuned.toml": lambda cwd, p: shutil.copy(DATA / "reproduce_tuned_smc.toml", p),
    "rig.toml": lambda cwd, p: p.write_text(_RIG_TOML, encoding="utf-8"),
    "ID/identified.toml": lambda cwd, p: p.write_text(_IDENTIFIED, encoding="utf-8"),
    "fit/identified.toml": lambda cwd, p: p.write_text(_IDENTIFIED, encoding="utf-8"),
    "ID/uncertainty.toml": lambda cwd, p: p.write_text(_UNCERTAINTY, encoding="utf-8"),
    "est.csv": lambda cwd, p: _record(cwd, p.name, 101),
    "val.csv": lambda cwd, p: _record(cwd, p.name, 201),
    "rig_est/timeseries.csv": lambda cwd, p: _record(cwd, "rig_est/timeseries.csv", 101),
    "rig_val/timeseries.csv": lambda cwd, p: _record(cwd, "rig_val/timeseries.csv", 201),
    "bench.fmu": lambda cwd, p: _run(f"ehservo export fmu --plant bench --out {p.name}", cwd),
}


#: stand-ins of one doc where its file means something else than elsewhere
_STAND_INS_OF = {
    "robustness.md": {"T/tuned.toml": lambda cwd, p: p.write_text(_TUNED_ON_IDENTIFIED, encoding="utf-8")},
}


def _stand_ins(words: list[str], cwd: Path, doc: Path) -> None:
    table = {**_STAND_INS, **_STAND_INS_OF.get(doc.name, {})}
    for word in words:
        for text in (word, word.partition(":")[2], word.partition("@")[2]):  # fmu:PATH, @FILE
            if text in table and not (cwd / text).exists():
                (cwd / text).parent.mkdir(parents=True, exist_ok=True)
                table[text](cwd, cwd / text)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = f"{ROOT / 'src'}{os.pathsep}{env.get('PYTHONPATH', '')}".rstrip(os.pathsep)
    env.setdefault("EHSERVO_COMPILE_NOTICE", "0")
    return env


def _workdir(tmp_path: Path) -> Path:
    for name in ("tests", "scripts", "benchmarks", "src", "docs"):
        (tmp_path / name).symlink_to(ROOT / name, target_is_directory=True)
    return tmp_path


def _allowed(words: list[str]) -> str | None:
    text = " ".join(words)
    return next((why for start, why in ALLOWED.items() if text.startswith(start)), None)


def _script(words: list[str]) -> tuple[str, str | None] | None:
    """``(script, first argument)`` of ``python SCRIPT ...``, else None."""
    words = _program(words)
    if words and re.fullmatch(r"python3?", Path(words[0]).name) and len(words) > 1 and words[1].endswith(".py"):
        return words[1], (words[2] if len(words) > 2 else None)
    return None


def _check_script(words: list[str], where: str) -> None:
    words = _program(words)
    script = ROOT / words[1]
    assert script.is_file(), f"{where}: {words[1]} does not exist"
    done = subprocess.run([sys.executable, str(script), "--help"], cwd=ROOT, env=_env(), capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, f"{where}: {words[1]} --help: {done.stderr[-1000:]}"
    for word in words[2:]:
        if word.startswith("--"):
            assert word.split("=")[0] in done.stdout, f"{where}: {words[1]} has no option {word}"


def _check_expensive(args: list[str], where: str, cwd: Path, monkeypatch, capsys) -> None:
    with monkeypatch.context() as m:
        m.chdir(cwd)
        for target, stub in _STOPS.items():
            m.setattr(target, stub)
        try:
            main(args)
        except _Stop:
            return  # every check passed: the work was about to start
        except SystemExit as exc:
            err = capsys.readouterr().err
            assert exc.code == 0, f"{where}: ehservo {shlex.join(args)} exits {exc.code}: {err.strip()}"


def _cheap(words: list[str], ctx: click.Context | None) -> bool:
    if ctx is not None:
        plant = ctx.params.get("plant") or ""
        return _subcommand(ctx) in _CHEAP and not plant.startswith("fmu:")
    script = _script(words)
    if script is not None:
        return any(s == script[0] and (a is None or a == script[1]) for s, a in _CHEAP_SCRIPTS)
    return True  # a shell one-liner (printf ... > file)


# --------------------------------------------------------------------------- the tests
def _commands() -> list[DocCommand]:
    return [c for path in DOCS for c in doc_commands(path)]


def test_a_script_behind_environment_assignments_is_not_run_as_a_one_liner():
    """docs/testing.md's ``NUMBA_DISABLE_JIT=1 python scripts/mutation.py control/smc.py``
    mutates the sources in place for minutes: it must be checked (``--help``), never run."""
    words = ["NUMBA_DISABLE_JIT=1", "python", "scripts/mutation.py", "control/smc.py", "--only", "60"]
    assert _script(words) == ("scripts/mutation.py", "control/smc.py")
    assert not _cheap(words, None)
    assert _ehservo_args(["EHSERVO_CACHE_DIR=/tmp/x", "ehservo", "params"]) == ["params"]
    assert _cheap(["printf", "x"], None)


def test_the_extraction_finds_the_documented_commands():
    """The extractor sees the README's commands, joins continuations and skips other blocks."""
    readme = doc_commands(ROOT / "README.md")
    texts = [c.text for c in readme]
    assert any(t.startswith("ehservo simulate --config run1/run.json") for t in texts)
    assert any(t.startswith("ehservo identify --data est.csv") and "--structures auto" in t for t in texts)
    assert not any(t.startswith(("from ehservo", "res = ")) for t in texts)  # the python block
    assert len(_commands()) > 60


def test_extraction_rules(tmp_path):
    doc = tmp_path / "x.md"
    doc.write_text("```bash\n$ printf 'a' > f  # comment\nehservo simulate \\\n  --out o\n```\n\n"
                   "```text\nehservo excite --kind chirp|prbs\n```\n\n```\nsome output\nehservo params\n```\n\n"
                   "text\n\n    python x.py --y\n    not a command\n", encoding="utf-8")
    got = [(c.line, c.text) for c in doc_commands(doc)]
    assert got == [(2, "printf 'a' > f  # comment"), (3, "ehservo simulate \\\n  --out o"),
                   (13, "ehservo params"), (18, "python x.py --y")]
    assert DocCommand(doc, 1, "a --b 'c d' && e  # f").segments() == [["a", "--b", "c d"], ["e"]]


@pytest.mark.parametrize("args, problem", [
    (["simulat", "--out", "x"], "No such command"),
    (["simulate", "--plantt", "bench"], "No such option"),
    (["tune", "--agents", "many"], "not a valid integer"),
    (["export", "fmuu"], "No such command"),
])
def test_parse_refuses_a_misspelt_command(args, problem):
    with pytest.raises(click.UsageError, match=problem):
        parse_cli(args)


def test_broken_doc_commands_are_reported(tmp_path, monkeypatch, capsys):
    """A cheap command that fails, an expensive one with a unit error, a misspelt subcommand,
    an unknown option and a missing script: one problem each; the good command passes."""
    doc = tmp_path / "bad.md"
    doc.write_text("```bash\n"
                   "ehservo simulate --duration 0.1 --reference 'step:final=20' --out a\n"
                   "ehservo tune --controller smc --duration 20mm --out T\n"
                   "ehservo simulat --out b\n"
                   "ehservo excite --kind chirp --amp 5mm --band 0.5..5Hz --duration 2s --colour red --out c.csv\n"
                   "python scripts/no_such_script.py --list\n"
                   "ehservo excite --kind chirp --amp 5mm --band 0.5..5Hz --duration 2s --out c.csv\n"
                   "```\n", encoding="utf-8")
    work = tmp_path / "work"
    work.mkdir()
    problems = check_doc(doc, _workdir(work), monkeypatch, capsys)
    assert len(problems) == 5, problems
    for line, text in zip(range(2, 7), ("has no unit", "unknown time unit", "No such command",
                                        "No such option", "does not exist")):
        assert any(p.startswith(f"bad.md:{line}:") and text in p for p in problems), (line, text, problems)
    assert (work / "c.csv").is_file()


def test_readme_outputs_do_not_collide():
    """No two different README commands write the same folder or file (a later one would
    refuse it, or replace what the reader has just made); running the same command again
    (the quick start's ``ehservo reproduce`` and the first line of "Using it") is a re-run."""
    seen: dict[str, tuple[str, list[str]]] = {}
    for cmd in doc_commands(ROOT / "README.md"):
        for words in cmd.segments():
            args = _ehservo_args(words)
            if args is None:
                continue
            ctx = parse_cli(args)
            out = ctx.params.get("out")
            if out is None:
                continue
            key = os.path.normpath(str(out))
            if key in seen:
                where, before = seen[key]
                assert before == args, f"{cmd.where} writes {key}, which {where} wrote"
            seen[key] = (cmd.where, args)


def check_doc(doc: Path, cwd: Path, monkeypatch, capsys) -> list[str]:
    """Check every command of ``doc`` in order in ``cwd``; the problems found, one line each."""
    problems: list[str] = []
    for cmd in doc_commands(doc):
        try:
            _check_command(cmd, cwd, monkeypatch, capsys)
        except AssertionError as exc:
            problems.append(str(exc).splitlines()[0] if str(exc) else f"{cmd.where}: failed")
    return problems


def _check_command(cmd: DocCommand, cwd: Path, monkeypatch, capsys) -> None:
    plans = []
    for words in cmd.segments():
        if _allowed(words) is not None:
            plans.append(("allowed", words, None))
            continue
        args = _ehservo_args(words)
        ctx = None
        if args is not None:
            try:
                ctx = parse_cli(args)
            except click.UsageError as exc:
                raise AssertionError(f"{cmd.where}: {exc.format_message()} in: {shlex.join(words)}") from None
        elif _script(words) is not None and not _cheap(words, None):
            _check_script(words, cmd.where)
            plans.append(("checked", words, None))
            continue
        plans.append(("run" if _cheap(words, ctx) else "expensive", words, args))
    for _, words, _ in plans:
        _stand_ins(words, cwd, cmd.path)
    if all(kind == "run" for kind, _, _ in plans):
        done = subprocess.run(["bash", "-c", cmd.text], cwd=cwd, env=_env(), capture_output=True, text=True,
                              timeout=900)
        err = done.stderr.strip().splitlines()
        assert done.returncode == 0, f"{cmd.where}: exit {done.returncode}: {err[-1] if err else ''}"
        return
    for kind, words, args in plans:
        if kind == "expensive":
            _check_expensive(args, cmd.where, cwd, monkeypatch, capsys)
        elif kind == "run":
            raise AssertionError(f"{cmd.where}: a cheap command chained to one that cannot run: {shlex.join(words)}")


@pytest.mark.slow
@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_doc_command_runs_or_parses(doc, tmp_path, monkeypatch, capsys):
    problems = check_doc(doc, _workdir(tmp_path), monkeypatch, capsys)
    assert not problems, "\n".join(problems)
