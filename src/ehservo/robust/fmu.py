"""An FMU as the plant of a robustness study (``ehservo robustness --plant fmu:PATH.fmu``).

``FmuStudyPlant`` is a *plant factory* of ``ehservo.robust.study``: a plant object that makes
its own samples (``sample``) and runs them (``simulate_samples``) in place of the compiled
batch, because the plant is a binary whose only handles are its parameters' start values.

How the values of a sample reach the FMU (the names of ``--vary`` / ``--uncertainty``):

* **an FMU ehservo exported from its bench** (``ehservo export fmu --plant bench``): the names
  are ehservo's own (``beta_e``, ``mt``, ``Ps``, ``coulomb_force`` ... with their units and
  rules: the grammar of ``ehservo.robust.uncertainty``). A sample is the bench of ``--params``
  with those values, packed (``BenchPlant.pack``) onto the FMU's parameters of the packed
  names (``Ps``, ``inv_mt`` = 1/mt, ``K_orifice``, ``lambda_max`` ...) and its initial state
  onto ``<state>_start`` (the chamber pressures start from ``Ps``): derived values follow as
  in the compiled bench, so the study reproduces ``robustness --plant bench`` sample by
  sample. The FMU's start values must be that bench's (checked: give the ``--params`` it was
  exported with).
* **any other FMU**: the names are the FMU's real parameters (causality ``parameter``,
  variability ``fixed`` or ``tunable``), values bare numbers in the FMU's unit or followed by
  exactly that unit (``kv=0.08..0.12``, ``tau=±20%`` around the start value,
  ``kv=normal(0.1, 5%)``); validity is the FMU's to decide (a sample it refuses fails with
  its message).

Workers: the FMU travels as bytes with every task (``data``, so a remote worker needs no
shared file system); each worker process writes and extracts its own copy once
(``_local_fmu``), and each run instantiates the FMU afresh (an fmpy instance cannot be
pickled, and an FMU need not be re-entrant). The runs of a task go one after the other.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ehservo.export.fmu_plant import FmuIO, FmuPlant
from ehservo.robust.uncertainty import (UncertaintySpace, combined_space, parse_factor, read_uncertainty_file,
                                        split_files, vary_items)

__all__ = ["FmuStudyPlant", "fmu_space"]


@dataclass(frozen=True)
class FmuStudyPlant:
    """An FMU as a study's plant (module docstring); ``from_fmu`` builds it.

    Parameters
    ----------
    filename : str
        The FMU's file name (for reports and messages).
    data : bytes
        The FMU file itself.
    io : FmuIO
        Its command input and position output.
    params : SystemParameters
        The nominal design model of the controller.
    bench : BenchPlant, optional
        For an ehservo bench FMU: the bench a sample is packed from.
    starts : tuple of (str, float)
        The start values of this sample (empty: the FMU's own).
    """

    filename: str
    data: bytes = field(repr=False)
    io: FmuIO
    params: Any
    bench: Any = None
    starts: tuple = ()
    path: str = ""

    name = "fmu"
    family = "fmu"
    n_states = 1
    default_estimator_name = "observer"
    default_daq_name = "ideal"
    default_substeps = 1

    @classmethod
    def from_fmu(cls, fmu: FmuPlant, bench=None) -> "FmuStudyPlant":
        """The study plant of ``fmu``; ``bench`` (a ``BenchPlant``) for an ehservo bench FMU,
        whose start values must then be that bench's packed values (``ValueError`` naming the
        first that differs)."""
        if bench is not None:
            from ehservo.model.bench import BENCH_LAYOUT

            tunable = fmu.tunable_parameters()
            names = list(BENCH_LAYOUT.names) + [f"{n}_start" for n in bench.state_names]
            packed = np.concatenate([bench.pack(bench.params, 1e-3), np.asarray(bench.initial_state(), float)])
            for name, value in zip(names, packed):
                start = tunable.get(name, (value, ""))[0]
                if not (start == value or (math.isnan(start) and math.isnan(value))
                        or abs(start - value) <= 1e-12 * abs(value)):
                    raise ValueError(f"{fmu.path.name} was exported from another bench than --params gives "
                                     f"({name}: {start!r} in the FMU, {float(value)!r} from --params); give the "
                                     f"--params it was exported with")
        return cls(fmu.path.name, Path(fmu.path).read_bytes(), fmu.io, fmu.params, bench, path=str(fmu.path))

    # ------------------------------------------------------------------ the factory protocol
    def sample(self, space: UncertaintySpace, values: Sequence[float], spec) -> "FmuStudyPlant":
        """This plant with the start values of one sample (``ValueError`` if the values are invalid
        for ehservo's bench; an FMU's own refusal shows when it runs)."""
        if self.bench is not None:
            from ehservo.model.bench import BENCH_LAYOUT

            base = self.bench.pack(self.bench.params, spec.ts)
            native = space.apply(self.bench, values)
            pp = native.pack(spec.nominal, spec.ts)  # the bench's own checks
            names = list(BENCH_LAYOUT.names) + [f"{n}_start" for n in native.state_names]
            new = np.concatenate([pp, np.asarray(native.initial_state(), dtype=float)])
            old = np.concatenate([base, np.asarray(self.bench.initial_state(), dtype=float)])
            starts = tuple((n, float(v)) for n, v, b in zip(names, new, old)
                           if not (v == b or (math.isnan(v) and math.isnan(b))))
        else:
            starts = tuple((f.name, float(v)) for f, v in zip(space.factors, values))
        return replace(self, starts=starts)

    def simulate_samples(self, plants: Sequence["FmuStudyPlant"], spec, seed: int):
        """The runs of ``plants`` (samples of this plant) one after the other: a ``BatchResult``
        like ``simulate_batch(..., log=False)``, non-finite runs marked failed; a run the FMU
        refuses (an error status) raises ``ValueError``, and ``run_chunk`` then runs the samples
        one by one so that only that sample fails, with the FMU's message as its reason."""
        from ehservo.export.fmu_plant import simulate_fmu_plant
        from ehservo.sim.simulation import BatchResult, SimulationError, _grid, _reference_column

        t = _grid(spec.duration, spec.ts)
        b = len(plants)
        y, u = np.full((b, t.size), np.nan), np.full((b, t.size), np.nan)
        failed, fail_time = np.zeros(b, dtype=bool), np.full(b, np.nan)
        for i, plant in enumerate(plants):
            try:
                res = simulate_fmu_plant(plant.local(), spec.controller, spec.reference, duration=spec.duration,
                                         ts=spec.ts, estimator=spec.estimator_used, daq=spec.daq_used,
                                         model=spec.nominal, rng=int(seed))
            except SimulationError as exc:
                when = getattr(exc, "time", None)
                if when is None and self.bench is not None and "non-finite" in getattr(exc, "fmu_message", ""):
                    when = getattr(exc, "step_end", None)  # the bench FMU's state left the finite numbers:
                    # the compiled loop's failure at the end of that step (ehservo.sim.loop)
                if when is None:  # the FMU answered with an error status: the study's run_chunk
                    raise ValueError(str(exc)) from None  # isolates the sample, the FMU's message its reason
                failed[i], fail_time[i] = True, float(when)
                continue
            y[i], u[i] = res.y, res.u
        return BatchResult(t=t, r=_reference_column(spec.reference, spec.duration, spec.ts), y=y, u=u,
                           failed=failed, fail_time=fail_time)

    def warm_up(self, controller, ts: float | None = None) -> None:
        """A four-period run at ``ts`` (default the FMU's step size, else 1 ms): extracts the FMU
        in this process and loads the controller's and the observer's compiled kernels
        (``ehservo.robust.executor.warm_up``)."""
        from ehservo.export.fmu_plant import simulate_fmu_plant
        from ehservo.sim.signals import Step

        md = self.local().model_description
        step = float(ts or (md.defaultExperiment.stepSize if md.defaultExperiment is not None else 0) or 1e-3)
        simulate_fmu_plant(self.local(), controller, Step(0.001), duration=3 * step, ts=step, model=self.params)

    def run_config(self, spec, values: Sequence[float], seed: int) -> dict[str, Any]:
        """The record of one sample's run (``worst/*/run.json``): the FMU, its start values and the
        loop around it. ``simulate --config`` does not replay FMU runs: run ``simulate --plant fmu:``."""
        plant = self.sample(spec.space, values, spec)
        return {"plant": {"kind": "fmu", "path": self.path or self.filename, "io": {"u": self.io.u, "y": self.io.y},
                          "starts": dict(plant.starts)},
                "controller": spec.controller.to_dict(), "reference": spec.reference.to_dict(),
                "estimator": spec.estimator_used.to_dict(), "daq": spec.daq_used.to_dict(),
                "model": spec.nominal.to_dict(), "duration": spec.duration, "ts": spec.ts, "seed": int(seed)}

    # ------------------------------------------------------------------ helpers
    def local(self) -> FmuPlant:
        """This sample as an ``FmuPlant`` on a copy of the FMU in this process."""
        return replace(_local_fmu(self.data, self.filename, self.io, self.params), starts=self.starts)

    def to_dict(self) -> dict[str, Any]:
        """JSON form (``summary.json``)."""
        out = {"kind": "fmu", "path": self.path or self.filename, "io": {"u": self.io.u, "y": self.io.y},
               "sha256": hashlib.sha256(self.data).hexdigest(),
               "mapping": "ehservo bench (BenchPlant.pack)" if self.bench is not None else "by name"}
        if self.bench is not None:
            out["bench"] = self.bench.to_dict()
        return out


_LOCAL: dict[tuple, FmuPlant] = {}


def _local_fmu(data: bytes, filename: str, io: FmuIO, params) -> FmuPlant:
    """The FMU of ``data`` written once per process into a temporary folder (removed at exit)."""
    import atexit
    import shutil
    import tempfile

    digest = hashlib.sha256(data).hexdigest()
    key = (digest, io)
    if key not in _LOCAL:
        folder = Path(tempfile.mkdtemp(prefix="ehservo-fmu-"))
        atexit.register(shutil.rmtree, folder, True)
        path = folder / (Path(filename).name or "plant.fmu")
        path.write_bytes(data)
        _LOCAL[key] = FmuPlant(path, io, params=params)
    return replace(_LOCAL[key], params=params)


def fmu_space(fmu: FmuPlant, bench=None, *, table: Mapping[str, Any] | None = None,
              table_source: str = "[uncertainty]", file: Any = None, vary: str | None = None,
              vary_source: str = "--vary") -> UncertaintySpace:
    """The uncertainty of a study on ``fmu`` from the three sources of ``combined_space`` (same
    precedence): ehservo's names and rules for an ehservo bench FMU (``bench`` given), the FMU's
    real parameters otherwise (module docstring). ``ValueError`` naming the source and the item;
    an unknown name lists the FMU's parameters."""
    if bench is not None:
        return combined_space(bench.params, bench.bench, table=table, table_source=table_source, file=file,
                              vary=vary, vary_source=vary_source)
    tunable = fmu.tunable_parameters()

    def space(items: Mapping[str, Any], source: str) -> UncertaintySpace:
        factors = []
        for name, text in items.items():
            if not isinstance(text, str):
                raise ValueError(f"{source}: {name}: must be a string such as \"±30%\" (got {text!r})")
            if name not in tunable:
                raise ValueError(f"{source}: {name}: not a parameter of {fmu.path.name}; its tunable parameters: "
                                 f"{', '.join(tunable) or 'none'}")
            start, unit = tunable[name]
            try:
                factors.append(parse_factor(name, text, start, target="fmu", unit=unit))
            except ValueError as exc:
                raise ValueError(f"{source}: {exc}") from None
        return UncertaintySpace(tuple(factors))

    result = space(dict(table or {}), table_source)
    files, rest = split_files(vary) if vary else ([], "")
    if file is not None:
        files = [str(file)] + files
    if len(files) > 1:
        raise ValueError(f"{vary_source}: one uncertainty file only (got {', '.join(files)})")
    if files:
        result = result.merged(space(read_uncertainty_file(files[0]), f"{files[0]} [uncertainty]"))
    if rest:
        result = result.merged(space(vary_items(rest, vary_source, example="kv=0.08..0.12"), vary_source))
    return result

