"""Record two benchmark episodes of a shipped model as its reproducibility check (``MODEL/checks.json``).

Reads a ``minik bench`` results file, takes the model's first realized episode and its first failed one (or the
second realized one when it never failed), and writes what reruns them (suite, task, layout, seed, sensing, noise,
controller spec) with their outcome. A failed episode is checked over its first ``FAILED_CHECK_STEPS`` steps only:
the rest of a run to the episode limit costs a minute or two of test time per check and pins nothing more of the
policy than its first 150 s do. ``tests/test_shipped_models.py`` reruns every model's checks and asserts the
same outcome, so a change that alters what a shipped policy does is caught.

Usage: ``python scripts/model_checks.py MODEL RESULTS_JSON`` (e.g. ``models/ppo3-dagger
out/learned/random-3/results.json``), or ``python scripts/model_checks.py MODEL --rerun``: rerun the episodes of
``MODEL/checks.json`` on today's code and record their outcomes (after a documented change of behaviour).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evaluation.runner import execute, load_results, recorded_job  # noqa: E402

KEYS = ("task", "layout", "seed", "sensor", "noise_model", "noise", "controller")
OUTCOME = ("realized", "time_to_realize", "collisions", "steps")
FAILED_CHECK_STEPS = 1500  # 150 s at dt = 0.1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model")
    parser.add_argument("results", nargs="?", help="a minik bench results.json (or --rerun)")
    parser.add_argument("--rerun", action="store_true", help="rerun the episodes of MODEL/checks.json")
    args = parser.parse_args()
    path = Path(args.model) / "checks.json"
    if args.rerun == (args.results is not None):
        parser.error("give either RESULTS_JSON or --rerun")
    if args.rerun:
        return rerun(path, json.loads(path.read_text()))
    data = load_results(args.results)
    episodes = [e for e in data["episodes"] if e["controller"].removeprefix("discovery+") == f"ppo:{args.model}"]
    if not episodes:
        raise SystemExit(f"no episode of ppo:{args.model} in {args.results}")
    realized = [e for e in episodes if e["realized"]]
    failed = [e for e in episodes if not e["realized"]]
    chosen = (realized[:1] + failed[:1]) if failed and realized else (realized or failed)[:2]
    checks = [{"suite": data["suite"], **{k: e[k] for k in KEYS}, "max_steps": e["max_steps"],
               "expected": {k: e[k] for k in OUTCOME}} for e in chosen]
    if any(not c["expected"]["realized"] for c in checks):  # rerun the failed one over its first steps
        return rerun(path, checks)
    return write(path, checks)


def rerun(path: Path, checks: list[dict]) -> int:
    """Run every check on today's code (a failed one over its first FAILED_CHECK_STEPS) and write the outcomes."""
    for check in checks:
        if not check["expected"]["realized"]:
            check["max_steps"] = min(check["max_steps"], FAILED_CHECK_STEPS)
        episode, _ = execute(recorded_job(check))
        check["expected"] = {k: episode[k] for k in OUTCOME}
    return write(path, checks)


def write(path: Path, checks: list[dict]) -> int:
    path.write_text(json.dumps(checks, indent=2) + "\n")
    print(f"wrote {path}: " + "; ".join(f"{c['task']} seed {c['seed']} -> realized {c['expected']['realized']}"
                                        for c in checks))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
