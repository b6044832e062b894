import os

import matplotlib
import numpy as np
import pytest
from PIL import Image

from evaluation.plots import plot_success_vs_noise, plot_time_to_realize
from minik_cli import main as cli_main
from minik_env import tasks
from minik_env.rendering import (
    View,
    check_video_path,
    check_writable_folder,
    plot_trajectories,
    render_frame,
    write_video,
)


@pytest.fixture
def svg_backend():
    """The process runs a backend other than Agg (as a human-mode session would); restored afterwards."""
    before = matplotlib.get_backend()
    matplotlib.use("svg")
    yield "svg"
    matplotlib.use(before)


def test_render_frame_colours_goal_edges():
    task = tasks.reference_task("edge_plus_path3")
    poses = np.array([[0, 0, 0], [1, 0, 0], [10, 0, 0], [12, 0, 0], [14, 0, 0]], dtype=float)
    view = View.around(poses[:, :2], 1.0, 400)
    frame = render_frame(poses, task, view, radius=0.21, fov=1.7, show_rho=True, caption="test")
    assert frame.shape == (400, 400, 3) and frame.dtype == np.uint8
    green = np.all(frame == (40, 170, 60), axis=-1).sum()
    assert green > 50  # edge 0-1 (1 m < rho) is satisfied and drawn green
    poses[1] = [5, 0, 0]  # now violated: red
    frame = render_frame(poses, task, view, radius=0.21)
    assert np.all(frame == (220, 40, 40), axis=-1).sum() > 50


def test_video_and_trajectory_files(tmp_path):
    frames = [np.full((32, 32, 3), c, np.uint8) for c in (0, 128, 255)]
    gif = write_video(frames, tmp_path / "a.gif", fps=5)
    assert Image.open(gif).n_frames == 3
    with pytest.raises(ValueError, match=".gif or .mp4"):
        write_video(frames, tmp_path / "a.avi")
    with pytest.raises(ValueError, match="no frames"):
        write_video([], tmp_path / "b.gif")
    trajectory = np.cumsum(np.random.default_rng(0).normal(size=(20, 5, 3)) * 0.1, axis=0)
    png = plot_trajectories(trajectory, tasks.reference_task("tree5"), tmp_path / "t.png")
    assert Image.open(png).size[0] > 100


def test_demo_command_realizes_and_writes_outputs(tmp_path, capsys):
    code = cli_main(["demo", "--goal", "edge_plus_path3", "--sensor", "oracle", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "REALIZED" in out and "path length per robot" in out and "collisions: 0" in out
    assert (tmp_path / "demo.gif").stat().st_size > 1000
    assert (tmp_path / "trajectories.png").stat().st_size > 1000


def test_video_paths_are_checked_before_anything_is_rendered(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    assert check_video_path(tmp_path / "new" / "run.MP4").name == "run.MP4"
    for path, message in ((tmp_path / "run.avi", "must end in .gif or .mp4, got 'run.avi'"),
                          (blocker / "run.gif", "a-file' is a file, not a folder"),
                          (blocker / "deeper" / "run.gif", "a-file' is a file, not a folder")):
        with pytest.raises(ValueError, match=message):
            check_video_path(path)
    (tmp_path / "dir.gif").mkdir()
    with pytest.raises(ValueError, match="is a folder"):
        check_video_path(tmp_path / "dir.gif")
    with pytest.raises(ValueError, match=".gif or .mp4"):
        write_video([np.zeros((8, 8, 3), np.uint8)], tmp_path / "sub" / "a.avi")
    assert not (tmp_path / "sub").exists() and not (tmp_path / "new").exists()  # nothing was created


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_unwritable_output_folder_is_refused(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    with pytest.raises(ValueError, match="is not writable"):
        check_writable_folder(locked / "out")


def test_cli_reports_bad_input(tmp_path, capsys):
    assert cli_main(["demo", "--goal", "hexagon", "--out", "/tmp/unused"]) == 2
    assert "unknown reference goal" in capsys.readouterr().err
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    assert cli_main(["demo", "--out", str(blocker)]) == 2  # before the episode, not after it
    assert "is a file, not a folder" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli_main(["demo", "--layout", "0"])
    assert "argument --layout: expected an integer >= 1, got '0'" in capsys.readouterr().err
    assert cli_main(["tasks"]) == 0
    assert "tree5" in capsys.readouterr().out


def test_plots_leave_the_process_backend_alone(tmp_path, svg_backend):
    # matplotlib.use("Agg") inside a plotting function would switch every later figure, human windows included
    trajectory = np.cumsum(np.random.default_rng(0).normal(size=(20, 5, 3)) * 0.1, axis=0)
    base = {"controller": "law", "sensor": "oracle", "noise_model": "gaussian", "time_to_first_realize": 1.0,
            "path_length": [1.0, 3.0], "collisions": 0, "min_separation": 0.6,
            "realized_on_estimates_not_truth": False, "estimate_error": None}
    episodes = [{**base, "task": task, "noise": noise, "realized": ok, "time_to_realize": 10.0 if ok else None}
                for task in ("a", "b") for noise in (0.0, 0.05) for ok in (True, False)]
    written = [plot_trajectories(trajectory, tasks.reference_task("tree5"), tmp_path / "t.png"),
               plot_success_vs_noise(episodes, tmp_path / "s.png"),
               plot_time_to_realize(episodes, tmp_path / "sub" / "r.png")]
    assert matplotlib.get_backend() == svg_backend
    assert [Image.open(path).format for path in written] == ["PNG"] * 3
