"""curve.png: titled with env, D and seed from config.json, the periodic evaluations
drawn as markers beside the training curve."""
import json
import os

import pytest

from hdpg import HDPG
from hdpg.callbacks import read_progress
from hdpg.runfolder import RunFolder, curve_series, curve_title, draw_curve

ENV = "InvertedPendulum-v4"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    run = RunFolder(tmp_path_factory.mktemp("curve") / "some-folder-name")
    run.create()
    model = HDPG(ENV, dim=32, seed=3, update_every=500, epochs=1, critic_epochs=1,
                 minibatch_size=100)
    run.write_config(model, 1000)
    run.train(model, 1000, checkpoint_every=None, eval_every=500, eval_episodes=2)
    model.close()
    return run


def test_title_from_config_not_the_folder(run, tmp_path):
    assert run.curve_title() == f"{ENV}, D = 32, seed 3"
    assert curve_title({"env": "Walker2d-v5", "dim": 1500, "seed": 0}) == \
        "Walker2d-v5, D = 1500, seed 0"
    assert curve_title({"env": "X-v0"}) == "X-v0"
    assert curve_title(None, fallback="runs/x") == "runs/x"
    bare = RunFolder(tmp_path / "bare")  # no config.json: the folder's name
    bare.create()
    assert bare.curve_title() == "bare"
    (tmp_path / "bare" / "config.json").write_text("{broken")
    assert bare.curve_title() == "bare"


def test_series_hold_the_training_curve_and_the_evaluations(run):
    rows = read_progress(run.progress_path)
    steps, means, eval_steps, eval_returns = curve_series(rows)
    assert steps == [500, 1000] and means == [r["mean_return_100"] for r in rows]
    assert eval_steps == [500, 1000]  # at 500 and at the end
    assert eval_returns == [r["eval_return"] for r in rows]
    # a row without an evaluation is no marker
    rows[0] = dict(rows[0], eval_return=None)
    assert curve_series(rows)[2:] == ([1000], [rows[1]["eval_return"]])


def test_curve_png_draws_the_evaluations(run, drawn_axes):
    assert run.write_curve() is True
    with open(run.curve_path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    (ax,) = drawn_axes
    assert ax.get_title() == f"{ENV}, D = 32, seed 3"
    line, markers = ax.get_lines()
    rows = read_progress(run.progress_path)
    assert list(markers.get_xdata()) == [500, 1000] and markers.get_marker() == "o"
    assert list(markers.get_ydata()) == pytest.approx([r["eval_return"] for r in rows])
    assert list(line.get_xdata()) == [500, 1000]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "training mean (last 100 episodes)", "deterministic eval"]
    assert not [f for f in os.listdir(run.path) if f.startswith(".")]


def test_draw_curve_without_evaluations(run):
    pytest.importorskip("matplotlib")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [dict(r, eval_return=None) for r in read_progress(run.progress_path)]
    fig, ax = plt.subplots()
    try:
        line, markers = draw_curve(ax, rows, color="C3", label="seed 3")
        assert len(markers.get_xdata()) == 0 and len(line.get_xdata()) == 2
        assert line.get_label() == "seed 3" and markers.get_label().startswith("_")
    finally:
        plt.close(fig)


def test_config_json_records_what_the_title_uses(run):
    with open(run.config_path) as f:
        config = json.load(f)
    assert (config["env"], config["dim"], config["seed"]) == (ENV, 32, 3)
