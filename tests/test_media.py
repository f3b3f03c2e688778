"""Videos of episodes and learning-curve plots."""

import imageio.v2 as imageio
import pytest

from cspr_gym.cli import main


@pytest.mark.parametrize("target, width", [("cspr_gym/Ellipse-v0", 80), ("agents/ellipse", 160)])
def test_render_video_at_50_fps(tmp_path, target, width):
    """An env id gives the baseline alone; an agent the baseline and the policy side by side."""
    out = tmp_path / "episode.mp4"
    assert main(["render", target, "--video", str(out), "--seconds", "0.2", "--width", "80", "--height",
                 "64"]) == 0
    reader = imageio.get_reader(out)
    frames = [f for f in reader]
    assert reader.get_meta_data()["fps"] == 50.0
    assert len(frames) == 10 and frames[0].shape == (64, width, 3) and frames[-1].std() > 5


def test_render_refuses_a_bad_video_name(tmp_path, capsys):
    assert main(["render", "--video", str(tmp_path / "x.avi")]) == 2
    assert "--video must name an .mp4 or .gif file; got" in capsys.readouterr().err


def test_learning_curve_plot(tmp_path, capsys):
    out = tmp_path / "curve.png"
    assert main(["learning-curve", "agents/ellipse", "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000
