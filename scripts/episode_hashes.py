"""Fixed-seed episode fingerprints, to check that a speed-up changes nothing (or only what it says it changes).

Usage::

    python scripts/episode_hashes.py --write docs/data/episode_hashes.json   # before a change
    python scripts/episode_hashes.py --check docs/data/episode_hashes.json   # after it: exit 1 on any difference

Each case runs one fixed-seed episode (random actions from a seeded generator, or a controller) and hashes, at every
step, every agent's observation (float32 bytes), reward, the integer and boolean infos and the estimate error, the
true poses, the contact counts and the estimate-error matrix. Cases: on-board and oracle at N = 5, the law and the
planner on the reference task tree5 from layout pos2 at noise 0.05, ``discovery+planner`` on cycle5 from pos7 (its
turn at pi/3, and robots that pass within the barrier's band, where the centre bound acts; and the same under
``minik_v5``'s settings, which must give ``minik_v5``'s hash of it; the planner's case under ``minik_v6``'s, which
must give ``minik_v6``'s), a lossy delayed link
at N = 7, the law at N = 10, N = 20 and 50, the image pipeline, the image-matched model (also at N = 20 with
dropout and outliers), the stereo and uniform noise models at N = 20, and odometry noise with dropout and outliers.

The hashes are bit-exact, so they depend on the machine's maths library as well as on the code (numpy's SIMD
kernels, OpenBLAS's by CPU): the file keeps one set per machine (``machine_line``), ``--write`` adds or replaces this
machine's set and keeps the others, and ``--check`` compares with this machine's set only. On a machine the file does
not know, make a set at a commit known to be good (``git worktree add``) and check against it. A change that alters
a case on purpose rewrites this machine's set and drops that case from the others (their machines are not at
hand): ``--check`` there says it is not stored, and checks the rest.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import minik_env  # noqa: E402
from controllers import make_controller  # noqa: E402
from controllers.base import receive_messages, send_messages  # noqa: E402
from minik_env import tasks  # noqa: E402


def episode_hash(A: np.ndarray, rho: float, steps: int, spec: str | None = None, seed: int = 0,
                 poses: np.ndarray | None = None, **config) -> tuple[int, str]:
    """(steps run, sha1 prefix) of one episode; ``spec`` None drives it with seeded random actions."""
    env = minik_env.parallel_env(A, rho, max_steps=10**6, **config)
    digest = hashlib.sha1()
    obs, infos = env.reset(seed=seed, options=None if poses is None else {"initial_poses": poses})
    controller = None
    if spec is not None:
        controller = make_controller(spec)
        controller.reset(env.team_spec())
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        if not env.agents:
            break
        if controller is None:
            actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        else:
            receive_messages(controller, infos)
            actions = controller(obs)
            send_messages(controller, env.comm)
        obs, rewards, _, _, infos = env.step(actions)
        for agent in sorted(obs):
            digest.update(obs[agent].tobytes())
            digest.update(np.float64(rewards[agent]).tobytes())
            info = infos[agent]
            digest.update(repr((info["collisions"], info["wall_contacts"], info["realized"], info["hold"],
                                info["known"], info.get("estimate_error"))).encode())
        digest.update(env.true_poses().tobytes())
        digest.update(env.contacts().tobytes())
        errors = env.estimate_errors()
        if errors is not None:
            digest.update(errors.tobytes())
    return env.step_count, digest.hexdigest()[:16]


def cases() -> dict[str, dict]:
    tree5, cycle5 = tasks.reference_task("tree5"), tasks.reference_task("cycle5")
    pos2 = tasks.reference_layout(2)
    return {
        "random-5": dict(A=tree5.A, rho=tree5.rho, steps=600),
        "random-5-oracle": dict(A=tree5.A, rho=tree5.rho, steps=400, observation="oracle"),
        "law-tree5-pos2": dict(A=tree5.A, rho=tree5.rho, steps=700, spec="discovery+law", poses=pos2,
                               noise_level=0.05),
        "planner-tree5-pos2": dict(A=tree5.A, rho=tree5.rho, steps=900, spec="planner", poses=pos2,
                                   noise_level=0.05),
        "discovery-planner-cycle5-pos7": dict(A=cycle5.A, rho=cycle5.rho, steps=400, spec="discovery+planner",
                                              poses=tasks.reference_layout(7), noise_level=0.05),
        # minik_v5's settings must keep minik_v5's episode (its hash is that case's of before minik_v6); the
        # planner's blind rule, whose reach has grown with the estimate's age since minik_v7, acted only on
        # estimates older than 60 s then, which this 27 s episode never holds: off, it drives as it did
        "discovery-planner-cycle5-pos7-v5": dict(A=cycle5.A, rho=cycle5.rho, steps=400,
                                                 spec="discovery:seen_turns=2+planner:blind_after_s=none",
                                                 poses=tasks.reference_layout(7),
                                                 noise_level=0.05, trust_range_factor=0.0, still_window_s=0.0,
                                                 provisional_lever=None),
        # and minik_v6's minik_v6's (the hash of planner-tree5-pos2 before minik_v7)
        "planner-tree5-pos2-v6": dict(A=tree5.A, rho=tree5.rho, steps=900, spec="planner", poses=pos2,
                                      noise_level=0.05, provisional_lever=None),
        "random-7-lossy": dict(A=tasks.path(7), rho=3.0, steps=500, comm_drop_rate=0.3, comm_delay_steps=3),
        "law-10": dict(A=tasks.path(10), rho=3.0, steps=500, spec="discovery+law"),
        "random-20": dict(A=tasks.path(20), rho=3.0, steps=200),
        "random-5-image": dict(A=tree5.A, rho=tree5.rho, steps=40, sensor="aruco_image"),
        "random-5-matched": dict(A=tree5.A, rho=tree5.rho, steps=300, sensor="marker_matched"),
        "random-5-faults": dict(A=tree5.A, rho=tree5.rho, steps=300, odometry_noise=0.1, dropout_rate=0.2,
                                outlier_rate=0.1, odometry="exact"),
        "random-50": dict(A=tasks.path(50), rho=3.0, steps=150),
        "random-20-matched-faults": dict(A=tasks.path(20), rho=3.0, steps=200, sensor="marker_matched",
                                         dropout_rate=0.1, outlier_rate=0.05),
        "random-20-stereo": dict(A=tasks.path(20), rho=3.0, steps=200, noise_model="stereo"),
        "random-20-uniform": dict(A=tasks.path(20), rho=3.0, steps=200, noise_model="uniform"),
    }


def machine_line() -> str:
    """The machine as far as the hashes depend on it: numpy picks its SIMD kernels (sin, cos, exp ...) by CPU, and
    kernels of different widths round differently."""
    try:  # numpy's private module: numpy._core from 2.0, numpy.core before
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:
        from numpy.core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    simd = [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
    return (f"{platform.machine()}, {platform.python_version()}, numpy {np.__version__}, "
            f"SIMD {simd[-1] if simd else 'baseline'}")


def stored_sets(path: Path) -> dict[str, dict]:
    """``{machine line: {case: {"steps", "hash"}}}`` of a hashes file (the one-machine layout of before included)."""
    data = json.loads(path.read_text())
    sets = ({machine: entry["cases"] for machine, entry in data["machines"].items()} if "machines" in data
            else {data["machine"]: data["cases"]})
    for machine, cases_ in sets.items():
        if not (isinstance(cases_, dict) and all(isinstance(c, dict) and set(c) == {"steps", "hash"}
                                                 for c in cases_.values())):
            raise ValueError(f"the set of {machine!r} is not {{case: {{'steps', 'hash'}}}}")
    return sets


def read_sets(path: Path, parser: argparse.ArgumentParser) -> dict[str, dict]:
    """:func:`stored_sets` of ``path`` ({} where there is no file yet); a file that is not a hashes file is refused
    by the parser (exit 2)."""
    if not path.is_file():
        return {}
    try:
        return stored_sets(path)
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        parser.error(f"{path}: not a hashes file ({exc})")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", type=Path, help="add this machine's hashes to this JSON file (others kept)")
    group.add_argument("--check", type=Path, help="compare with this machine's hashes in this JSON file; exit 1 on "
                                                  "a difference")
    args = parser.parse_args(argv)
    here = machine_line()
    if args.check is not None and not args.check.is_file():
        parser.error(f"--check: no such file {args.check}")
    if args.write is not None and args.write.exists() and not args.write.is_file():
        parser.error(f"--write: {args.write} is not a file")
    sets = read_sets(args.check or args.write, parser)
    expected = sets.get(here) if args.check else None
    if args.check and expected is None:
        parser.error(f"--check: {args.check} has no hashes for this machine ({here!r}; it has "
                     f"{', '.join(map(repr, sets)) or 'none'}): bit-exact hashes of another CPU or maths library "
                     f"differ with the same code; --write them here at a commit known to be good, then --check")
    result, differ, unstored = {}, [], []
    for name, case in cases().items():
        steps, digest = episode_hash(**case)
        result[name] = {"steps": steps, "hash": digest}
        if expected is None:
            same = ""
        elif name not in expected:  # dropped from this set where a change made it stale and nobody could remake it
            same = "  not stored"
            unstored.append(name)
        else:
            same = "  same" if expected[name] == result[name] else "  DIFFERS"
        if same == "  DIFFERS":
            differ.append(name)
        print(f"{name:20s} {steps:5d} steps  {digest}{same}", flush=True)
    if args.write is not None:
        sets = {**read_sets(args.write, parser), here: result}  # read again: another machine may have written
        args.write.parent.mkdir(parents=True, exist_ok=True)
        partial = args.write.with_name(args.write.name + ".partial")  # renamed over the file: never half-written
        try:
            partial.write_text(json.dumps({"machines": {m: {"cases": c} for m, c in sorted(sets.items())}},
                                          indent=1) + "\n")
            partial.replace(args.write)
        finally:
            partial.unlink(missing_ok=True)
        return 0
    if differ:
        print(f"differ from {args.check}: {', '.join(differ)}")
        return 1
    unchecked = f"; not stored for this machine, so not checked: {', '.join(unstored)}" if unstored else ""
    print(f"all {len(result) - len(unstored)} stored cases the same as {args.check} ({here}){unchecked}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
