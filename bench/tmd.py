"""Benchmark of the TMD recommendations and the paper's study (issue 7).

Cases:
- ``recommend_3``: a 3-TMD recommendation (palm at 0.45, 2%, tremor at 6.6 Hz, 75.4 kg, 1.75 m),
  everything included (model, optimisation, sensitivity, response curves). Target: under 1 s.
- ``recommend_5``: the same with 5 TMDs. Target: under 3 s.
- ``study``: the paper's 10 cases for the 4 joint-damping variants (40 optimisations).

Prints JSON; ``--write-docs`` also updates docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, machine_text, save, timed, write_docs_section
from tremorlab.biomech.recommend import recommend
from tremorlab.biomech.study import run_study


def _recommend(n: int) -> dict[str, Any]:
    return recommend(peak_hz=6.6, body_mass_kg=75.4, height_m=1.75, n=n, mass_ratio=0.02)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args()
    result: dict[str, Any] = {"benchmark": "tmd", "machine": machine()}
    for n, target in ((3, 1.0), (5, 3.0)):
        stats = timed(functools.partial(_recommend, n), repeat=5)
        rec = _recommend(n)
        result[f"recommend_{n}"] = {
            **stats,
            "n_evaluations": rec["optimizer"]["n_evaluations"],
            "predicted_reduction_pct": rec["predicted_reduction_pct"],
            "target_s": target,
            "meets_target": stats["median_s"] < target,
        }
    study_stats = timed(run_study, repeat=1, warmup=0)
    study = run_study()
    result["study"] = {
        **study_stats,
        "optimisations": len(study["cases"]) * len(study["variants"]),
        "cases": [
            {k: c[k] for k in ("segment", "position", "n", "mass_ratio", "paper_reduction_pct")}
            | {"by_damping": c["by_damping"]}
            for c in study["cases"]
        ],
    }
    print(json.dumps(result, indent=2))
    save("tmd", result)
    if args.write_docs:
        m = result["machine"]
        r3, r5, st = result["recommend_3"], result["recommend_5"], result["study"]
        write_docs_section(
            "tmd",
            "## TMD recommendations and the paper's study (`bench/tmd.py`)\n\n"
            + machine_text(m)
            + "\n\n"
            "| case | designs evaluated | median | range | target | met |\n"
            "|---|---|---|---|---|---|\n"
            f"| 3-TMD recommendation (palm, 2%, 6.6 Hz) | {r3['n_evaluations']:,} "
            f"| {r3['median_s']:.3f} s | {r3['min_s']:.3f}-{r3['max_s']:.3f} s | < 1 s "
            f"| {'yes' if r3['meets_target'] else 'NO'} |\n"
            f"| 5-TMD recommendation | {r5['n_evaluations']:,} | {r5['median_s']:.3f} s "
            f"| {r5['min_s']:.3f}-{r5['max_s']:.3f} s | < 3 s "
            f"| {'yes' if r5['meets_target'] else 'NO'} |\n"
            f"| the paper's study, {st['optimisations']} optimisations | - "
            f"| {st['median_s']:.1f} s | one run | - | - |\n",
        )


if __name__ == "__main__":
    main()
