"""robust/fmu.py pinned (issue 25) on duck types of the FMU (no FMU is built): the bench check of
``from_fmu`` at its tolerance, the start values a sample sets (the bench's packed values that
change, or the FMU's own names), the runs and their failures (``simulate_fmu_plant`` replaced),
the warm-up's step, run.json and summary forms, the per-process copy, and ``fmu_space``'s
sources and messages. The real FMUs are tests/test_fmu_robustness.py's."""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import ehservo.export.fmu_plant as fmu_plant
from ehservo.control import PID
from ehservo.export.fmu_plant import FmuIO
from ehservo.model.bench import BENCH_LAYOUT, BenchPlant
from ehservo.model.parameters import SystemParameters
from ehservo.robust import fmu
from ehservo.robust.fmu import FmuStudyPlant, fmu_space
from ehservo.robust.study import StudySpec
from ehservo.robust.uncertainty import parse_vary
from ehservo.sim.signals import Step
from ehservo.sim.simulation import SimulationError

P0 = SystemParameters()
BENCH = BenchPlant()


class FakeFmu:
    """What FmuStudyPlant.from_fmu and fmu_space read of an FmuPlant."""

    def __init__(self, path, tunable):
        self.path, self.io, self.params, self._tunable = Path(path), FmuIO(), P0, tunable

    def tunable_parameters(self):
        return dict(self._tunable)


def _packed(plant=BENCH):
    names = list(BENCH_LAYOUT.names) + [f"{n}_start" for n in plant.state_names]
    return dict(zip(names, np.concatenate([plant.pack(plant.params, 1e-3), plant.initial_state()]).tolist()))


@pytest.fixture
def file(tmp_path):
    path = tmp_path / "cyl.fmu"
    path.write_bytes(b"fmu bytes")
    return path


# --------------------------------------------------------------------------- from_fmu
def test_from_fmu_reads_the_file_and_keeps_name_io_and_params(file):
    plant = FmuStudyPlant.from_fmu(FakeFmu(file, {}))
    assert (plant.filename, plant.data, plant.io, plant.params, plant.bench, plant.starts, plant.path) == (
        "cyl.fmu", b"fmu bytes", FmuIO(), P0, None, (), str(file))
    assert (plant.name, plant.family, plant.n_states, plant.default_estimator_name, plant.default_daq_name,
            plant.default_substeps) == ("fmu", "fmu", 1, "observer", "ideal", 1)


def test_from_fmu_accepts_the_benchs_own_start_values_within_1e_12(file):
    starts = {k: (v, "") for k, v in _packed().items()}
    starts["Ps"] = (starts["Ps"][0] * (1 + 0.5e-12), "Pa")
    del starts["Bp"]  # a packed name the FMU does not list: nothing to compare
    plant = FmuStudyPlant.from_fmu(FakeFmu(file, starts), BENCH)
    assert plant.bench is BENCH and plant.data == b"fmu bytes"


@pytest.mark.parametrize("name, start", [("Ps", 5e6 * (1 + 3e-12)), ("inv_mt", 0.05), ("P1_start", 0.0)])
def test_from_fmu_names_the_first_start_value_of_another_bench(file, name, start):
    starts = {k: (v, "") for k, v in _packed().items()}
    starts[name] = (start, "")
    with pytest.raises(ValueError) as exc:
        FmuStudyPlant.from_fmu(FakeFmu(file, starts), BENCH)
    assert str(exc.value) == (f"cyl.fmu was exported from another bench than --params gives ({name}: {start!r} in "
                              f"the FMU, {_packed()[name]!r} from --params); give the --params it was exported with")


def test_from_fmu_compares_nan_with_nan(file, monkeypatch):
    packed = _packed()
    monkeypatch.setattr(BenchPlant, "pack", lambda self, p, ts: np.r_[math.nan, np.array(list(packed.values()))[
        1:len(BENCH_LAYOUT.names)]])
    starts = {k: (v, "") for k, v in packed.items()}
    starts["Ps"] = (math.nan, "")
    assert FmuStudyPlant.from_fmu(FakeFmu(file, starts), BENCH).bench is BENCH
    starts["Ps"] = (5e6, "")
    with pytest.raises(ValueError, match=r"\(Ps: 5000000.0 in the FMU, nan from --params\)"):
        FmuStudyPlant.from_fmu(FakeFmu(file, starts), BENCH)


# --------------------------------------------------------------------------- samples
def _spec(plant, space, **kw):
    base = dict(plant=plant, controller=PID(kp=2.0), reference=Step(0.01, at=0.001), space=space, samples=2,
                duration=0.004, ts=1e-3)
    return StudySpec(**{**base, **kw})


def _plant(bench=None, starts=()):
    return FmuStudyPlant("cyl.fmu", b"fmu bytes", FmuIO(), P0, bench, starts, "/x/cyl.fmu")


def test_a_foreign_sample_sets_the_factors_by_name():
    space = fmu_space(FakeFmu("c.fmu", {"kv": (0.1, ""), "tau": (0.02, "s")}), vary="kv=0.08..0.12,tau=±20%")
    plant = _plant()
    got = plant.sample(space, [np.float64(0.09), 0.021], _spec(plant, space))
    assert got.starts == (("kv", 0.09), ("tau", 0.021)) and type(got.starts[0][1]) is float
    assert got.filename == "cyl.fmu" and plant.starts == ()


def test_a_bench_sample_sets_the_packed_values_that_change():
    space = parse_vary("mt=20..60kg,Ps=4..6MPa", BENCH.params, BENCH.bench)
    plant = _plant(BENCH)
    spec = _spec(plant, space)
    got = dict(plant.sample(space, [40.0, 5e6], spec).starts)
    native = space.apply(BENCH, [40.0, 5e6])
    assert got == {"inv_mt": 1.0 / 40.0}  # Ps at its nominal value: nothing else moves
    assert native.pack(P0, 1e-3)[list(BENCH_LAYOUT.names).index("inv_mt")] == got["inv_mt"]
    moved = dict(plant.sample(space, [25.0, 4e6], spec).starts)
    assert moved["Ps"] == 4e6 and "inv_mt" not in moved and moved["P1_start"] != _packed()["P1_start"]
    assert "x_pos_start" not in moved and "inv_mt" not in moved
    assert set(moved) <= set(_packed())
    assert plant.sample(space, [25.0, 5e6], spec).starts == ()


def test_a_bench_sample_packs_at_the_studys_step_and_nominal_model(monkeypatch):
    seen = []
    original = BenchPlant.pack

    def pack(self, model, ts):
        seen.append((model, ts))
        return original(self, model, ts)

    monkeypatch.setattr(BenchPlant, "pack", pack)
    space = parse_vary("mt=20..60kg", BENCH.params, BENCH.bench)
    other = SystemParameters(mt=30.0)
    plant = _plant(BENCH)
    plant.sample(space, [40.0], _spec(plant, space, model=other, ts=2e-3))
    assert seen == [(BENCH.params, 2e-3), (other, 2e-3)]


def test_an_invalid_bench_sample_raises():
    space = parse_vary("mt=20..60kg", BENCH.params, BENCH.bench)
    plant = _plant(BENCH)
    with pytest.raises(ValueError, match="mt"):
        plant.sample(space, [-1.0], _spec(plant, space))


# --------------------------------------------------------------------------- runs
@dataclass(frozen=True)
class Local:
    key: str
    starts: tuple = ()
    model_description: object = None


@pytest.fixture
def runs(monkeypatch):
    calls = []

    def simulate(local, controller, reference, **kw):
        calls.append((local, controller, reference, kw))
        behaviour = dict(local.starts).get("kv", 0.0)
        n = int(round(kw["duration"] / kw["ts"])) + 1
        if behaviour == 1.0:
            err = SimulationError("simulation: the loop became non-finite at t = 0.002 s")
            err.time = 0.002
            raise err
        if behaviour == 2.0:
            err = SimulationError("simulation: the FMU reported an error (non-finite x)")
            err.fmu_message, err.step_end = "state non-finite", 0.003
            raise err
        if behaviour == 3.0:
            err = SimulationError("simulation: the FMU reported an error (bad value)")
            err.fmu_message = "bad value"
            raise err
        return SimpleNamespace(y=np.full(n, behaviour), u=np.full(n, -behaviour))

    monkeypatch.setattr(fmu_plant, "simulate_fmu_plant", simulate)
    monkeypatch.setattr(fmu, "_local_fmu", lambda data, filename, io, params: Local(f"{filename}:{len(data)}"))
    return calls


def test_the_runs_one_by_one_with_the_loops_arguments(runs):
    plant = _plant()
    space = fmu_space(FakeFmu("c.fmu", {"kv": (0.1, "")}), vary="kv=0..5")
    spec = _spec(plant, space, noise_seeds=1)
    batch = plant.simulate_samples([plant.sample(space, [0.5], spec), plant.sample(space, [1.0], spec),
                                    plant.sample(space, [0.25], spec)], spec, np.int64(7))
    np.testing.assert_array_equal(batch.t, np.arange(5) * 1e-3)
    np.testing.assert_array_equal(batch.r, [0.0, 0.01, 0.01, 0.01, 0.01])
    np.testing.assert_array_equal(batch.y[0], np.full(5, 0.5))
    np.testing.assert_array_equal(batch.u[2], np.full(5, -0.25))
    assert np.isnan(batch.y[1]).all() and np.isnan(batch.u[1]).all()
    assert batch.failed.tolist() == [False, True, False]
    np.testing.assert_array_equal(batch.fail_time, [np.nan, 0.002, np.nan])
    local, ctrl, ref, kw = runs[0]
    assert local == Local("cyl.fmu:9", (("kv", 0.5),)) and ctrl is spec.controller and ref is spec.reference
    assert kw == {"duration": 0.004, "ts": 1e-3, "estimator": spec.estimator_used, "daq": spec.daq_used,
                  "model": P0, "rng": 7}
    assert type(kw["rng"]) is int


def test_an_fmu_error_raises_for_run_chunk_and_a_bench_fmus_non_finite_state_fails_the_run(runs):
    space = fmu_space(FakeFmu("c.fmu", {"kv": (0.1, "")}), vary="kv=0..5")
    foreign = _plant()
    spec = _spec(foreign, space)
    with pytest.raises(ValueError) as exc:
        foreign.simulate_samples([foreign.sample(space, [3.0], spec)], spec, 1)
    assert str(exc.value) == "simulation: the FMU reported an error (bad value)"
    assert exc.value.__cause__ is None and exc.value.__suppress_context__
    with pytest.raises(ValueError, match="non-finite x"):  # a foreign FMU's message is not read
        foreign.simulate_samples([foreign.sample(space, [2.0], spec)], spec, 1)
    bench = dataclasses.replace(foreign, bench=BENCH)
    got = bench.simulate_samples([dataclasses.replace(foreign, starts=(("kv", 2.0),))], spec, 1)
    assert got.failed.tolist() == [True] and got.fail_time.tolist() == [0.003]
    with pytest.raises(ValueError, match="bad value"):
        bench.simulate_samples([dataclasses.replace(foreign, starts=(("kv", 3.0),))], spec, 1)


def test_warm_up_steps_three_periods(runs, monkeypatch):
    def local_with(step):
        exp = None if step is None else SimpleNamespace(stepSize=step)
        md = SimpleNamespace(defaultExperiment=exp)
        monkeypatch.setattr(fmu, "_local_fmu", lambda *a: Local("l", (), md))

    plant = _plant()
    for step, ts, want in ((2e-3, None, 2e-3), (None, None, 1e-3), (0.0, None, 1e-3), (2e-3, 5e-4, 5e-4)):
        local_with(step)
        runs.clear()
        plant.warm_up("ctrl", ts)
        ((local, ctrl, ref, kw),) = runs
        assert ctrl == "ctrl" and kw == {"duration": 3 * want, "ts": want, "model": P0}
        assert ref.to_dict() == {"kind": "step", "final": 0.001, "at": 0.0, "initial": 0.0}


def test_run_config_and_to_dict():
    space = fmu_space(FakeFmu("c.fmu", {"kv": (0.1, "")}), vary="kv=0..5")
    plant = _plant()
    spec = _spec(plant, space)
    cfg = plant.run_config(spec, [0.5], np.int64(4))
    assert cfg == {"plant": {"kind": "fmu", "path": "/x/cyl.fmu", "io": {"u": "u", "y": "x_pos"},
                             "starts": {"kv": 0.5}},
                   "controller": spec.controller.to_dict(), "reference": spec.reference.to_dict(),
                   "estimator": spec.estimator_used.to_dict(), "daq": spec.daq_used.to_dict(),
                   "model": P0.to_dict(), "duration": 0.004, "ts": 1e-3, "seed": 4}
    assert type(cfg["seed"]) is int
    nameless = dataclasses.replace(plant, path="")
    assert nameless.run_config(spec, [0.5], 1)["plant"]["path"] == "cyl.fmu"
    sha = hashlib.sha256(b"fmu bytes").hexdigest()
    assert plant.to_dict() == {"kind": "fmu", "path": "/x/cyl.fmu", "io": {"u": "u", "y": "x_pos"}, "sha256": sha,
                               "mapping": "by name"}
    assert nameless.to_dict()["path"] == "cyl.fmu"
    bench = dataclasses.replace(plant, bench=BENCH).to_dict()
    assert bench["mapping"] == "ehservo bench (BenchPlant.pack)" and bench["bench"] == BENCH.to_dict()


def test_local_sets_the_samples_starts(monkeypatch):
    monkeypatch.setattr(fmu, "_local_fmu", lambda data, filename, io, params: Local(f"{filename}|{params.mt}"))
    plant = _plant(starts=(("kv", 0.5),))
    assert plant.local() == Local("cyl.fmu|25.0", (("kv", 0.5),))


def test_the_fmu_is_written_once_per_process_and_content(monkeypatch):
    @dataclass(frozen=True)
    class Made:
        path: Path
        io: FmuIO
        params: object = None

    made = []
    monkeypatch.setattr(fmu, "FmuPlant", lambda path, io, params=None: made.append(path) or Made(path, io, params))
    monkeypatch.setattr(fmu, "_LOCAL", {})
    import atexit
    import shutil

    cleanups = []
    monkeypatch.setattr(atexit, "register", lambda *args: cleanups.append(args))
    other = SystemParameters(mt=40.0)
    a = fmu._local_fmu(b"one", "dir/a.fmu", FmuIO(), P0)
    b = fmu._local_fmu(b"one", "b.fmu", FmuIO(), other)
    assert len(made) == 1 and a.path == b.path and a.path.name == "a.fmu" and a.path.read_bytes() == b"one"
    assert cleanups == [(shutil.rmtree, a.path.parent, True)]  # removed at exit, errors ignored
    assert a.params is P0 and b.params is other and a.path.parent.name.startswith("ehservo-fmu-")
    c = fmu._local_fmu(b"two", "", FmuIO(), P0)
    d = fmu._local_fmu(b"one", "a.fmu", FmuIO(u="cmd"), P0)
    assert len(made) == 3 and c.path.name == "plant.fmu" and c.path.read_bytes() == b"two" and d.io.u == "cmd"
    for func, folder, ignore in cleanups:  # atexit was replaced: remove them here
        func(folder, ignore)
    assert not a.path.parent.exists()


# --------------------------------------------------------------------------- fmu_space
FOREIGN = FakeFmu("toy.fmu", {"kv": (0.1, "m/s"), "tau": (0.02, "s")})


def test_fmu_space_from_the_three_sources_the_explicit_one_wins(tmp_path):
    file = tmp_path / "u.toml"
    file.write_text('[uncertainty]\nkv = "0.05..0.06"\ntau = "±10%"\n')
    space = fmu_space(FOREIGN, table={"kv": "0.01..0.02", "tau": "±50%"}, file=file, vary="kv=0.08..0.12m/s")
    by = {f.name: f for f in space.factors}
    assert (by["kv"].a, by["kv"].b) == (0.08, 0.12) and by["kv"].target == "fmu"
    assert by["tau"].a == pytest.approx(0.018) and by["tau"].b == pytest.approx(0.022)
    via_vary = fmu_space(FOREIGN, vary=f"@{file},kv=0.08..0.12")
    assert [(f.name, f.a, f.b) for f in via_vary.factors] == [(f.name, f.a, f.b) for f in space.factors]
    only_table = fmu_space(FOREIGN, table={"tau": "0.01..0.03s"})
    assert [(f.name, f.a, f.b) for f in only_table.factors] == [("tau", 0.01, 0.03)]
    assert fmu_space(FOREIGN).factors == ()


@pytest.mark.parametrize("kw, message", [
    ({"table": {"kv": 0.1}}, "[uncertainty]: kv: must be a string such as \"±30%\" (got 0.1)"),
    ({"vary": "zeta=±10%"}, "--vary: zeta: not a parameter of toy.fmu; its tunable parameters: kv, tau"),
    ({"vary": "zeta=±10%", "vary_source": "-V"}, "-V: zeta: not a parameter of toy.fmu; its tunable parameters: "
                                                  "kv, tau"),
    ({"table": {"zeta": "1..2"}, "table_source": "T"}, "T: zeta: not a parameter of toy.fmu; its tunable "
                                                        "parameters: kv, tau"),
    ({"vary": "@a.toml,@b.toml"}, "--vary: one uncertainty file only (got a.toml, b.toml)"),
    ({"vary": "@b.toml", "file": "a.toml"}, "--vary: one uncertainty file only (got a.toml, b.toml)"),
])
def test_fmu_space_messages(kw, message):
    with pytest.raises(ValueError) as exc:
        fmu_space(FOREIGN, **kw)
    assert str(exc.value) == message


def test_fmu_space_parse_errors_name_the_source_and_no_tunables_say_none(tmp_path):
    with pytest.raises(ValueError) as exc:
        fmu_space(FOREIGN, vary="kv=0.1..0.2N")
    assert str(exc.value).startswith("--vary: kv: ") and exc.value.__cause__ is None
    with pytest.raises(ValueError, match=r"^--vary: ") as exc:
        fmu_space(FOREIGN, vary="kv")  # malformed item: the example is the FMU's kind of item
    assert str(exc.value) == "--vary: malformed item 'kv'; write name=range, e.g. kv=0.08..0.12"
    with pytest.raises(ValueError) as exc:
        fmu_space(FakeFmu("none.fmu", {}), vary="kv=1..2")
    assert str(exc.value) == "--vary: kv: not a parameter of none.fmu; its tunable parameters: none"
    file = tmp_path / "u.toml"
    file.write_text('[uncertainty]\nzeta = "1..2"\n')
    with pytest.raises(ValueError) as exc:
        fmu_space(FOREIGN, file=file)
    assert str(exc.value).startswith(f"{file} [uncertainty]: zeta: not a parameter of toy.fmu")


def test_a_bench_fmus_space_is_ehservos_grammar(tmp_path):
    space = fmu_space(FOREIGN, BENCH, table={"mt": "20..30kg"}, vary="coulomb_force=50..150N",
                      vary_source="-V", table_source="T")
    assert [(f.name, f.target) for f in space.factors] == [("mt", "plant"), ("coulomb_force", "bench")]
    with pytest.raises(ValueError, match="^-V: "):
        fmu_space(FOREIGN, BENCH, vary="kv=1..2", vary_source="-V")
    with pytest.raises(ValueError, match="^T: "):
        fmu_space(FOREIGN, BENCH, table={"kv": "1..2"}, table_source="T")
    file = tmp_path / "u.toml"
    file.write_text('[uncertainty]\nmt = "21..22kg"\n')
    (f,) = fmu_space(FOREIGN, BENCH, file=file).factors
    assert (f.a, f.b) == (21.0, 22.0)


def test_the_bytes_are_not_shown_and_the_path_defaults_to_none():
    plant = FmuStudyPlant("cyl.fmu", b"fmu bytes", FmuIO(), P0)
    assert plant.path == "" and plant.to_dict()["path"] == "cyl.fmu" and "fmu bytes" not in repr(plant)
