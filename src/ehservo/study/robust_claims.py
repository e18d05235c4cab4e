"""The robust-tuning cases' results: robust- vs nominally tuned gains on held-out plants (issue 12).

Not claims of the paper: the report shows them in their own section
("Nominal vs robust tuning on held-out plants"), ``report.json["robust_claims"]``.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

from ehservo.study.verdicts import Claim, Comparison, Verdict, _verdict

__all__ = ["IAE_RESOLUTION", "robust_claims"]

#: below this difference of two IAE statistics [m s] they count as equal (the claims' IAE resolution)
IAE_RESOLUTION = 1e-9


def robust_claims(outcomes: Sequence[Any]) -> list:
    """One claim per compared kind: robust-tuned ``stat`` of the held-out IAE < the nominally tuned one's."""
    out = []
    for oc in outcomes:
        c = oc.case
        for kind in c.controllers:
            nom, rob = oc.get(kind, "nominal"), oc.get(kind, "robust")
            a, b = rob.stat(c.stat), nom.stat(c.stat)
            holds = bool(b - a > IAE_RESOLUTION)
            rel = (a / b - 1.0) * 100.0 if b and math.isfinite(b) and math.isfinite(a) else math.nan
            others = ", ".join(f"{w} {rob.stat(w) * 1e3:.4g} vs {nom.stat(w) * 1e3:.4g}"
                               for w in ("mean", "p95", "max") if w != c.stat)
            trade = ("; lower on the nominal plant too, so this is no trade of nominal for worst-case "
                     "performance" if rob.nominal_iae < nom.nominal_iae - IAE_RESOLUTION else
                     "; paid for on the nominal plant" if holds and rob.nominal_iae > nom.nominal_iae else "")
            text = (f"{c.id}: {c.stat} of the IAE over {len(oc.values)} held-out plants (seed {c.seed}): robust-tuned "
                    f"{a * 1e3:.5g} mm s {'<' if holds else 'not <'} nominally tuned {b * 1e3:.5g} mm s "
                    f"({rel:+.2f} %); {others} mm s; nominal plant {rob.nominal_iae * 1e3:.5g} vs "
                    f"{nom.nominal_iae * 1e3:.5g} mm s{trade}")
            values = {"stat": c.stat, "robust_iae_m_s": a, "nominal_iae_m_s": b, "relative_pct": rel,
                      "held_out": int(len(oc.values)), "seed": c.seed}
            name = kind.upper()
            out.append(Claim(
                id=f"robust_{kind}_{c.id}",
                statement=f"On held-out plants the robust-tuned {name} has a lower {c.stat} tracking error (IAE) "
                          f"than the nominally tuned {name}.",
                source="ehservo (issue 12, robust tuning); not a claim of the paper",
                method=f"{c.stat} of the per-plant IAE ({' + '.join(s.name for s in c.scenarios)}) over "
                       f"{len(oc.values)} plants drawn ({c.design}, seed {c.seed}) from {c.vary}, the controller "
                       f"designed on the nominal model, noise seed {c.noise_seed}; strict, {IAE_RESOLUTION:g} m s "
                       f"resolution",
                ours=_verdict([Comparison(text, holds, values)]), paper=Verdict("not checked", ())))
    return out
