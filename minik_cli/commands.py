"""The ``minik`` command line: ``minik demo``, ``minik tasks``, ``minik run``, ``minik bench``, ``minik train``.

``minik demo`` runs the realization law (after the discovery turn, on on-board sensing) on the tree5 goal from
the reference layout pos1 until it is realized, with a progress line, then prints the result and writes a GIF of
the run and a PNG of the trajectories into ``--out`` (default ``out/demo``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def cmd_demo(args: argparse.Namespace) -> int:
    import minik_env
    from controllers import make_controller, with_discovery
    from evaluation.cli import progress_line
    from evaluation.episode import run_episode
    from minik_env import tasks
    from minik_env.rendering import check_writable_folder, plot_trajectories, write_video

    check_writable_folder(args.out, what="--out")  # before the episode, not after it
    task = tasks.reference_task(args.goal)
    env = minik_env.parallel_env(task.A, task.rho, task.collision_distance, observation=args.sensor,
                                 max_steps=args.max_steps, render_size=480)
    spec = args.controller if args.sensor == "oracle" else with_discovery(args.controller)
    controller = make_controller(spec)
    layout = tasks.reference_layout(args.layout)
    print(f"minik demo: {spec} on {args.goal} from reference layout pos{args.layout}, {args.sensor} sensing, "
          f"seed {args.seed}")
    record, trace = run_episode(env, controller, seed=args.seed, initial_poses=layout, record_frames=True,
                                frame_every=10, progress=progress_line("  running", env.config.dt))
    sys.stderr.write("\n")
    out = Path(args.out)
    gif = write_video(trace.frames, out / "demo.gif", fps=10)  # one frame per simulated second: 10x speed
    png = plot_trajectories(trace.trajectory, task, out / "trajectories.png",
                            title=f"{spec} on {args.goal}, pos{args.layout} ({args.sensor})")
    status = "REALIZED" if record.realized else "NOT realized"
    when = f"at t = {record.time_to_realize:.1f} s" if record.realized else f"within {record.sim_time:.0f} s"
    first = "-" if record.time_to_first_realize is None else f"{record.time_to_first_realize:.1f}"
    print(f"result: {status} {when} (first realized at {first} s)")
    print("path length per robot [m]: " + ", ".join(f"{p:.2f}" for p in record.path_length))
    print(f"collisions: {record.collisions} robot-robot, {record.wall_contacts} wall; "
          f"min separation {record.min_separation:.2f} m")
    if record.estimate_error is not None:
        print(f"placement error at the end: median {record.estimate_error:.3f} m, "
              f"max {record.estimate_error_max:.3f} m")
    print(f"wrote {gif} and {png}")
    return 0 if record.realized else 1


def cmd_tasks(args: argparse.Namespace) -> int:
    from minik_env import tasks

    print("reference goals (5 robots, rho = 3 m; data from berkaygumus/minik-simulation 516103d):")
    for name in tasks.REFERENCE_GOALS:
        A = tasks.reference_goal(name)
        edges = [f"{i}-{j}" for i in range(5) for j in range(i + 1, 5) if A[i, j]]
        print(f"  {name:<16} edges {' '.join(edges)}")
    print(f"reference layouts: pos1..pos{len(tasks.reference_data()['layouts'])}")
    print("goal builders: " + ", ".join(f"{k}N" for k in tasks.GOAL_BUILDERS) + " (e.g. cycle6)")
    from evaluation.suite import list_suites

    print("benchmark suites:")
    for name, description in list_suites():
        print(f"  {name:<16} {description}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from evaluation.cli import nonnegative_int, positive_int

    parser = argparse.ArgumentParser(prog="minik", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="the realization law on tree5 from pos1, with a GIF and a PNG")
    demo.add_argument("--goal", default="tree5", help="reference goal (default tree5)")
    demo.add_argument("--layout", type=positive_int, default=1, help="reference layout 1..10 (default 1)")
    demo.add_argument("--sensor", choices=["onboard", "oracle"], default="onboard")
    demo.add_argument("--controller", default="law", help="controller spec (default law)")
    demo.add_argument("--seed", type=nonnegative_int, default=0)
    demo.add_argument("--max-steps", type=positive_int, default=6000,
                      help="episode limit in 0.1 s steps (default 600 s)")
    demo.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    demo.set_defaults(func=cmd_demo)
    tasks_p = sub.add_parser("tasks", help="list goals, layouts and benchmark suites")
    tasks_p.set_defaults(func=cmd_tasks)
    from evaluation.cli import add_commands
    from training.cli import add_commands as add_training_commands

    add_commands(sub)
    add_training_commands(sub)
    return parser


#: Exit status after Ctrl-C: 128 + SIGINT, what a shell reports for a process that SIGINT ended.
EXIT_INTERRUPTED = 130


def main(argv: list[str] | None = None) -> int:
    """Run a ``minik`` command; a bad input is one ``error:`` line and exit status 2, Ctrl-C one ``interrupted``
    line (``minik bench`` says where its finished episodes are) and exit status 130, neither with a traceback."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"minik {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        detail = f": {exc}" if str(exc) else ""
        print(f"minik {args.command}: interrupted{detail}", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    raise SystemExit(main())
