"""The architecture's rules, checked: generated dispatch in sync, no import cycle, layers one way,
kernel caches keyed by source, and the "add a controller" recipe of docs/architecture.md."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest

from ehservo.control.registry import CONTROLLER_CLASSES
from ehservo.control.pid import PID
from ehservo.core import cache
from ehservo.core.layout import Layout
from ehservo.model.linear import Linear3Plant
from ehservo.sim import codegen
from ehservo.sim.signals import Step
from ehservo.sim.simulation import _execute, _prepare, default_daq, default_estimator, simulate

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
import package_graph  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from toy_controller import ToyPD  # noqa: E402


# --------------------------------------------------------------------------- generated dispatch
def test_generated_dispatch_matches_the_registries():
    here = Path(codegen.__file__).parent
    for name, text in codegen.generate().items():
        assert (here / name).read_text(encoding="utf-8") == text, (
            f"{name} is stale: run python -m ehservo.sim.codegen")
    assert codegen.main(["--check"]) == 0


def test_drift_is_detected():
    reg = codegen.default_registries()
    grown = codegen.Registries(reg.plants, reg.controllers + (ToyPD,), reg.estimators)
    assert codegen.generate(grown) != codegen.generate(reg)
    assert "def run_one__linear3__toypd(" in codegen.generate(grown)["_kernels.py"]


def test_every_registered_controller_has_a_kernel_and_a_layout():
    from ehservo.sim._kernels import KERNELS

    for cls in CONTROLLER_CLASSES:
        assert isinstance(cls.layout, Layout) and cls.layout.names, cls
        assert len(cls.signal_units) == len(cls.signal_names), cls
        assert getattr(importlib.import_module(cls.__module__), cls.kernel) is not None
        for family in ("linear3", "linear5", "bench_rk4", "bench_dp54"):
            assert (family, cls.name) in KERNELS


def test_the_bench_has_one_loop_per_integrator_and_a_run_picks_its_own():
    """The bench's loops: one per integrator, so an RK4 run never compiles DP54 (issue 21)."""
    from ehservo.model.bench import BenchPlant
    from ehservo.model.bench_loop import bench_loop_step_dp54, bench_loop_step_rk4
    from ehservo.sim._kernels import KERNELS

    assert BenchPlant.loop_families() == {"bench_rk4": "bench_loop_step_rk4", "bench_dp54": "bench_loop_step_dp54"}
    assert Linear3Plant.loop_families() == {"linear3": "linear3_step"}
    assert Linear3Plant.loop_family("dp54") == "linear3"  # linear plants ignore the integrator
    with pytest.raises(ValueError, match="integrator"):
        BenchPlant.loop_family("euler")
    assert "dp54_period" not in bench_loop_step_rk4.py_func.__code__.co_names
    assert "bench_step" not in bench_loop_step_dp54.py_func.__code__.co_names
    text = codegen.generate()["_kernels.py"]
    rk4_loop = text[text.index("def run_one__bench_rk4__pid("):text.index("def run_batch__bench_rk4__pid(")]
    assert "bench_loop_step_rk4(" in rk4_loop and "dp54" not in rk4_loop
    plant, pid = BenchPlant(), PID(kp=4.0)
    for integrator, family in ((None, "bench_dp54"), ("rk4", "bench_rk4"), ("dp54", "bench_dp54")):
        prep = _prepare([plant], [pid], Step(final=0.02, at=0.1), duration=0.2, ts=1e-3, substeps=None,
                        integrator=integrator, estimator=default_estimator(plant), daq=default_daq(plant),
                        models=[plant.params], load=None, x0=None, rng=0)
        assert prep.kernels == KERNELS[(family, "pid")], integrator


# --------------------------------------------------------------------------- imports
def test_no_import_cycle_and_layers_run_one_way():
    graph = package_graph.module_graph()
    assert len(graph) > 30
    assert package_graph.cycles(graph) == []
    assert package_graph.layer_violations(graph) == []


def test_cycle_and_layer_checks_can_fail(tmp_path):
    pkg = tmp_path / "ehservo"
    (pkg / "model").mkdir(parents=True)
    (pkg / "sim").mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "model" / "__init__.py").write_text("")
    (pkg / "sim" / "__init__.py").write_text("")
    (pkg / "model" / "a.py").write_text("def f():\n    from ehservo.sim.b import g\n")
    (pkg / "sim" / "b.py").write_text("from ehservo.model.a import f\n")
    graph = package_graph.module_graph(pkg)
    assert package_graph.cycles(graph) == [["ehservo.model.a", "ehservo.sim.b"]]
    assert package_graph.layer_violations(graph) == ["ehservo.model.a -> ehservo.sim.b"]


def test_architecture_doc_shows_the_current_diagram():
    doc = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    assert package_graph.mermaid(package_graph.module_graph()) in doc


# --------------------------------------------------------------------------- stale caches
def test_cache_folder_follows_every_kernel_source(tmp_path):
    sources = cache.kernel_sources()
    names = {p.name for p in sources}
    assert {"loop.py", "_kernels.py", "_dispatch.py", "smc.py", "dsvsc.py", "bench.py", "codegen.py"} <= names
    root = tmp_path / "pkg"
    root.mkdir()
    (root / "a.py").write_text("@njit\ndef f(): return 1\n")
    (root / "b.py").write_text("x = 1\n")
    before = cache.source_hash(root=root)
    (root / "b.py").write_text("x = 2\n")  # not a kernel source
    assert cache.source_hash(root=root) == before
    (root / "a.py").write_text("@njit\ndef f(): return 2\n")
    assert cache.source_hash(root=root) != before


def test_numba_uses_the_hashed_cache_folder():
    import numba

    folder = cache.cache_dir()
    assert folder.name == f"numba-{cache.source_hash()}"
    assert numba.config.CACHE_DIR == str(folder)


# --------------------------------------------------------------------------- add a controller
def _toy_package(tmp_path: Path, name: str) -> object:
    """docs/architecture.md's recipe on a copy: one new file (ToyPD), one registry line, regenerate."""
    reg = codegen.default_registries()
    grown = codegen.Registries(reg.plants, reg.controllers + (ToyPD,), reg.estimators)
    pkg = tmp_path / name
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    codegen.write(pkg, grown, package=name)
    sys.path.insert(0, str(tmp_path))
    try:
        return importlib.import_module(f"{name}._kernels")
    finally:
        sys.path.remove(str(tmp_path))


def test_a_new_controller_through_the_registry_runs_in_the_loop(tmp_path):
    kernels = _toy_package(tmp_path, "ehservo_toy_kernels")
    plant, ref = Linear3Plant(), Step(final=0.02, at=0.1)
    est, daq = default_estimator(plant), default_daq(plant)
    toy, pid = ToyPD(kp=4.0, kv=0.05), PID(kp=4.0, kd=0.05)
    prep = _prepare([plant], [toy], ref, duration=1.0, ts=1e-3, substeps=None, estimator=est, daq=daq,
                    models=[plant.params], load=None, x0=None, rng=0, kernel_table=kernels.KERNELS)
    assert prep.kernels == kernels.KERNELS[("linear3", "toypd")]
    out = _execute(prep, len(toy.signal_names), True)
    assert out["fail"][0] == -1
    expected = simulate(plant, pid, ref, duration=1.0)
    np.testing.assert_allclose(out["y"][0], expected.y, rtol=0, atol=1e-15)
    np.testing.assert_allclose(out["u"][0], expected.u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out["log"][0][:, 0] / plant.params.Kf, expected.e, rtol=0, atol=1e-15)


def test_an_unregistered_controller_is_refused():
    with pytest.raises(ValueError, match="no compiled loop .* 'toypd'"):
        simulate(Linear3Plant(), ToyPD(), Step(final=0.02), duration=0.1)
