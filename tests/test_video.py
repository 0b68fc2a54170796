"""hdpg eval --video: deterministic episodes of a real MuJoCo env rendered headless to a
GIF and an MP4 (hdpg/video.py), and its one-line errors."""
import builtins
import os

import numpy as np
import pytest
from click.testing import CliRunner

from hdpg.cli.main import main

iio = pytest.importorskip("imageio.v3", reason="the video extra: pip install 'hdpg[video]'")
ENV = "InvertedPendulum-v4"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    out = tmp_path_factory.mktemp("video") / "run"
    r = run("train", "--env", ENV, "--dim", 32, "--steps", 1000, "--update-every", 500,
            "--quiet", "--eval-every", 0, "--out", out)
    assert r.exit_code == 0, r.output
    return out


@pytest.mark.parametrize("ext", [".gif", ".mp4"])
def test_a_video_of_the_evaluated_episodes(model, tmp_path, ext):
    path = tmp_path / f"clip{ext}"
    r = run("eval", model, "--episodes", 3, "--video-episodes", 2, "--json", "--video", path)
    assert r.exit_code == 0, r.output
    lengths = __import__("json").loads(r.output)["lengths"]
    frames = iio.imread(path)
    # every frame of the first two episodes (InvertedPendulum renders at 25 fps: none
    # thinned), the reset's included
    assert frames.shape == (lengths[0] + lengths[1] + 2, 480, 480, 3)
    lit = (frames.astype(int).sum(-1) > 60).mean(axis=(1, 2))
    assert np.all(lit > 0.01)  # the pole and the cart are drawn, not a black frame
    assert not np.array_equal(frames[1], frames[-1])  # the pole moves
    assert not list(tmp_path.glob("*.partial*"))


def test_video_errors_are_one_line(model, tmp_path, monkeypatch):
    r = run("eval", model, "--video", tmp_path / "clip.avi")
    assert r.exit_code == 2 and "one of .mp4, .gif" in r.output
    (tmp_path / "taken.gif").write_bytes(b"mine")
    r = run("eval", model, "--video", tmp_path / "taken.gif")
    assert r.exit_code == 2 and "exists" in r.output
    assert (tmp_path / "taken.gif").read_bytes() == b"mine"
    real = builtins.__import__

    def no_imageio(name, *args, **kw):
        if name.startswith("imageio"):
            raise ImportError(name)
        return real(name, *args, **kw)
    (tmp_path / "a_file").write_text("")
    r = run("eval", model, "--video", tmp_path / "a_file" / "clip.gif")
    assert r.exit_code == 2 and "no folder" in r.output and "Traceback" not in r.output
    if os.path.isdir("/sys/kernel"):  # a folder where no file can be made, even by root
        r = run("eval", model, "--episodes", 1, "--video", "/sys/clip.gif")
        assert r.exit_code == 2 and "cannot write in /sys" in r.output, r.output
        assert "Traceback" not in r.output
    monkeypatch.setattr(builtins, "__import__", no_imageio)
    r = run("eval", model, "--video", tmp_path / "clip.mp4")
    assert r.exit_code == 2 and "pip install 'hdpg[video]'" in r.output
    assert "Traceback" not in r.output
