"""hdpg.callbacks (the learn() protocol, the progress bar, the CSV schema, checkpoints),
hdpg.runfolder, and the config constraints that generate the CLI's option types."""
import csv
import dataclasses
import io
import os
import signal
from types import SimpleNamespace

import pytest

from hdpg import HDPG, HDPGConfig, kernels
from hdpg.callbacks import (EVAL_COLUMNS, PROGRESS_COLUMNS, BaseCallback, CallbackList,
                            CheckpointCallback, CSVLogger, FunctionCallback, ProgressBarCallback,
                            make_callback, read_progress)
from hdpg.runfolder import RunFolder, trim_progress

kernels.set_num_threads(1)
ENV = "InvertedPendulum-v4"
TINY = dict(dim=32, update_every=200, epochs=1, critic_epochs=1, minibatch_size=100)


def tiny_model(seed=0, **kw):
    return HDPG(ENV, seed=seed, **TINY, **kw)


class Recorder(BaseCallback):
    """Records every hook; stops (returns False) at update ``stop_at`` if given."""

    def __init__(self, stop_at=None, result=True):
        super().__init__()
        self.events, self.stop_at, self.result = [], stop_at, result

    def _init_callback(self):
        self.events.append(("init", self.model.num_timesteps))

    def _on_training_start(self):
        self.events.append(("start", self.total_timesteps, self.start_timesteps,
                            self.num_timesteps))

    def _on_update(self):
        self.events.append(("update", self.n_calls, self.num_timesteps,
                            self.stats["env_steps"]))
        return False if self.n_calls == self.stop_at else self.result

    def _on_training_end(self):
        self.events.append(("end", self.num_timesteps))


# ------------------------------------------------------------ the protocol
def test_hooks_in_order_with_counts():
    model, cb = tiny_model(), Recorder()
    model.learn(1000, callback=cb)
    assert cb.model is model
    assert cb.events == [("init", 0), ("start", 1000, 0, 0)] + [
        ("update", k, 200 * k, 200 * k) for k in range(1, 6)] + [("end", 1000)]
    # a second learn() with the same callback: n_calls goes on, the target is absolute
    cb.events.clear()
    model.learn(400, callback=cb)
    assert cb.events == [("init", 1000), ("start", 1400, 1000, 1000),
                         ("update", 6, 1200, 1200), ("update", 7, 1400, 1400), ("end", 1400)]


def test_false_stops_after_that_update_and_end_is_called():
    model, cb = tiny_model(), Recorder(stop_at=2)
    model.learn(2000, callback=cb)
    assert model.num_timesteps == 400 and model.num_updates == 2
    assert [e[0] for e in cb.events] == ["init", "start", "update", "update", "end"]


def test_subclass_returning_none_stops_as_in_sb3():
    model = tiny_model()
    model.learn(2000, callback=Recorder(result=None))
    assert model.num_timesteps == 200


def test_plain_functions_still_work():
    seen = []
    model = tiny_model()
    model.learn(600, callback=lambda m, s: seen.append((m is model, s["env_steps"])))
    assert seen == [(True, 200), (True, 400), (True, 600)]  # None continues
    seen.clear()
    model.learn(2000, callback=lambda m, s: seen.append(s["updates"]) or False)
    assert seen == [4] and model.num_timesteps == 800
    assert isinstance(make_callback(print), FunctionCallback)


def test_callback_list_calls_every_child_and_stops_if_any_asks():
    a, b = Recorder(stop_at=2), Recorder()
    calls = []
    model = tiny_model()
    model.learn(2000, callback=[a, b, lambda m, s: calls.append(s["updates"])])
    assert model.num_timesteps == 400
    for cb in (a, b):  # b sees update 2 although a stopped there
        assert [e[:2] for e in cb.events if e[0] == "update"] == [("update", 1), ("update", 2)]
        assert cb.events[-1] == ("end", 400)
    assert calls == [1, 2]


def test_end_is_called_after_an_error_and_after_ctrl_c():
    class Boom(Recorder):
        def _on_update(self):
            super()._on_update()
            raise RuntimeError("boom")

    model, cb = tiny_model(), Boom()
    with pytest.raises(RuntimeError, match="boom"):
        model.learn(1000, callback=cb)
    assert cb.events[-1] == ("end", 200)

    end = Recorder()

    def interrupt(m, s):
        if s["updates"] == 3:
            os.kill(os.getpid(), signal.SIGINT)
    model = tiny_model()
    with pytest.raises(KeyboardInterrupt):
        model.learn(2000, callback=[interrupt, end])
    assert model.num_timesteps == 600 and end.events[-1] == ("end", 600)


def test_make_callback_forms():
    assert isinstance(make_callback(None), CallbackList)
    cb = Recorder()
    assert make_callback(cb) is cb
    bar = make_callback(cb, progress_bar=True)
    assert isinstance(bar.callbacks[0], ProgressBarCallback) and bar.callbacks[1] is cb
    nested = make_callback([cb, [print]])
    assert isinstance(nested.callbacks[1], CallbackList)
    with pytest.raises(TypeError, match="callback must be"):
        make_callback(42)


# -------------------------------------------------------------- checkpoints
def test_checkpoint_every_k_updates_in_the_models_own_count(tmp_path, monkeypatch):
    path = tmp_path / "model.npz"
    model = tiny_model()
    saved = []
    real_save = model.save
    monkeypatch.setattr(model, "save", lambda p: (saved.append(model.num_updates), real_save(p)))
    model.learn(1000, callback=CheckpointCallback(path, every_updates=2))
    assert saved == [2, 4]
    assert HDPG.load(path).num_updates == 4
    model.learn(1000, callback=CheckpointCallback(path, every_updates=2))  # updates 6..10
    assert saved == [2, 4, 6, 8, 10]
    with pytest.raises(ValueError, match="every_updates"):
        CheckpointCallback(path, 0)


# ---------------------------------------------------------------- CSV schema
def test_csv_logger_schema_append_and_wall_clock(tmp_path):
    path = tmp_path / "progress.csv"
    model = tiny_model()
    model.learn(600, callback=CSVLogger(path))
    with open(path, newline="") as f:
        assert next(csv.reader(f)) == PROGRESS_COLUMNS
    rows = read_progress(path)
    assert [r["env_steps"] for r in rows] == [200, 400, 600]
    assert [r["batch_steps"] for r in rows] == [200, 200, 200]
    assert [r["updates"] for r in rows] == [1, 2, 3]
    for col in PROGRESS_COLUMNS:  # every column is filled, but the evaluation's (none ran)
        assert (rows[-1][col] is None) == (col in EVAL_COLUMNS), col
    # append: the wall clock goes on from the last row; a short last batch is logged as such
    log = CSVLogger(path, append=True, keep_rows=True)
    model.learn(300, callback=log)
    rows2 = read_progress(path)
    assert [r["env_steps"] for r in rows2] == [200, 400, 600, 800, 900]
    assert [r["batch_steps"] for r in log.rows] == [200, 100]
    walls = [r["wall_s"] for r in rows2]
    assert walls == sorted(walls) and walls[3] > walls[2]
    # without append the file starts over; a foreign header is refused, not mixed in
    model.learn(200, callback=CSVLogger(path))
    assert [r["env_steps"] for r in read_progress(path)] == [1100]
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="has the columns a,b"):
        model.learn(200, callback=CSVLogger(tmp_path / "other.csv", append=True))
    assert (tmp_path / "other.csv").read_text() == "a,b\n1,2\n"


def test_csv_logger_in_memory_only(tmp_path):
    log = CSVLogger(None, keep_rows=True)
    tiny_model().learn(400, callback=log)
    assert [r["env_steps"] for r in log.rows] == [200, 400] and log.last_row is log.rows[-1]
    assert set(log.rows[0]) == set(PROGRESS_COLUMNS)


# -------------------------------------------------------------- progress bar
class TTY(io.StringIO):
    def isatty(self):
        return True


def drive(cb, start, total, updates, stats):
    """Call a callback as learn() would, on a stand-in model (no env, no kernels)."""
    model = SimpleNamespace(num_timesteps=start)
    cb.init_callback(model)
    cb.on_training_start(total)
    for steps in updates:
        model.num_timesteps = steps
        cb.on_update(dict(stats, env_steps=steps))
    cb.on_training_end()


def test_progress_bar_shows_absolute_counts_of_a_resumed_run():
    stats = dict(episodes=40, mean_return_100=12.5, sigma=0.5)
    out = io.StringIO()
    drive(ProgressBarCallback(out), 321000, 1000000, [324000, 327000], stats)
    lines = out.getvalue().splitlines()
    assert lines[0] == "resuming at 321000 of 1000000 steps"
    assert len(lines) == 2  # off a terminal: not every update; the last state at the end
    assert lines[1].startswith("327000/1000000 (32%)")
    assert "mean return (last 40 episodes) 12.5" in lines[1] and "ETA" in lines[1]
    assert "3000/" not in out.getvalue() and "/679000" not in out.getvalue()
    tty = TTY()
    drive(ProgressBarCallback(tty), 321000, 1000000, [324000], stats)
    assert "324000/1000000" in tty.getvalue() and "ETA" in tty.getvalue()
    assert "/679000" not in tty.getvalue()


def test_progress_bar_is_honest_about_the_episode_count_and_quiet_in_logs():
    out = io.StringIO()
    drive(ProgressBarCallback(out), 0, 1000, [10], dict(episodes=0, mean_return_100=float("nan")))
    assert "no episode finished yet" in out.getvalue() and "mean return" not in out.getvalue()
    out = io.StringIO()
    drive(ProgressBarCallback(out), 0, 1_000_000, [*range(3000, 1_000_000, 3000), 1_000_000],
          dict(episodes=500, mean_return_100=1.0, sigma=0.1))
    lines = out.getvalue().splitlines()
    assert 10 <= len(lines) <= 11  # one per 10% (the run took less than a minute)
    assert lines[-1].startswith("1000000/1000000 (100%)")
    assert "mean return (last 100 episodes)" in lines[-1]


# ---------------------------------------------------------------- run folder
def test_trim_progress_drops_rows_past_the_checkpoint_and_migrates_old_headers(tmp_path):
    p = tmp_path / "progress.csv"
    old = ["env_steps", "wall_s", "mean_return_100", "episodes", "sigma", "updates",
           "steps_per_s", "explained_variance", "approx_kl", "clip_frac", "epochs", "update_s"]
    p.write_text(",".join(old) + "\n500,1.5,3,4,0.6,1,300,0.1,0.01,0.1,2,0.2\n"
                 "1000,3,4,8,0.6,2,300,0.1,0.01,0.1,2,0.2\n"
                 "1500,9.9,1,1,0.6,3,1,0,0,0,2,0.1\n1800,9")
    trim_progress(p, 1000)
    rows = read_progress(p)
    with open(p, newline="") as f:
        assert next(csv.reader(f)) == PROGRESS_COLUMNS
    assert [r["env_steps"] for r in rows] == [500, 1000]
    assert rows[1]["wall_s"] == 3.0 and rows[1]["update_s"] == 0.2 and rows[1]["actor_s"] is None
    inode = os.stat(p).st_ino
    trim_progress(p, 1000)  # nothing to change: the file is not rewritten
    assert os.stat(p).st_ino == inode
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".")]


def test_run_folder_trains_resumes_and_checkpoints_from_python(tmp_path):
    run = RunFolder(tmp_path / "run")
    run.create()
    model = tiny_model()
    run.write_config(model, steps=800, command=["test"])
    run.train(model, 400, checkpoint_every=1)
    assert HDPG.load(run.model_path).num_timesteps == 400
    with open(run.progress_path, "a") as f:
        f.write("600,99")  # a row torn by a kill
    (tmp_path / "run" / ".tmp-model.npz-left").write_bytes(b"x")  # a killed save
    model = run.load()
    run.train(model, 800)
    assert run.train(model, 800) is model  # already there: nothing happens
    rows = read_progress(run.progress_path)
    assert [r["env_steps"] for r in rows] == [200, 400, 600, 800]
    assert [r["wall_s"] for r in rows] == sorted(r["wall_s"] for r in rows)
    assert HDPG.load(run.model_path).num_timesteps == 800
    assert not [f for f in os.listdir(run.path) if f.startswith(".")]
    with pytest.raises(FileExistsError):
        run.create()


def test_run_folder_saves_a_checkpoint_on_ctrl_c(tmp_path):
    run = RunFolder(tmp_path / "run")
    run.create()
    model = tiny_model()

    def interrupt(m, s):
        if s["updates"] == 2:
            os.kill(os.getpid(), signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        run.train(model, 5000, checkpoint_every=None, callback=interrupt)
    assert HDPG.load(run.model_path).num_timesteps == 400
    assert [r["env_steps"] for r in read_progress(run.progress_path)] == [200, 400]


def test_write_curve_is_atomic_png(tmp_path):
    pytest.importorskip("matplotlib")
    run = RunFolder(tmp_path / "run")
    run.create()
    run.train(tiny_model(), 400, checkpoint_every=None)
    assert run.write_curve() is True
    with open(run.curve_path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    assert not [f for f in os.listdir(run.path) if f.startswith(".")]


# ---------------------------------------------------- config constraints
FIELDS = dataclasses.fields(HDPGConfig)


def cli_option(name):
    from hdpg.cli.train import train
    return next(p for p in train.params if p.name == name)


@pytest.mark.parametrize("f", FIELDS, ids=[f.name for f in FIELDS])
def test_every_default_passes_its_cli_option_and_its_check(f):
    check = f.metadata["check"]
    opt = cli_option(f.name)
    if f.default is None:  # "not given": D by env
        assert opt.default is None
        return
    assert check.accepts(f.default)
    if opt.is_flag:
        assert check.accepts(True) and check.accepts(False)
        return
    text = repr(f.default) if isinstance(f.default, float) else str(f.default)
    assert opt.type.convert(text, opt, None) == f.default
    assert type(opt.type) is type(check.click_type())


@pytest.mark.parametrize("name, bad", [
    ("obs_norm_every", -1), ("update_every", 0), ("gamma", 1.5), ("adam_beta1", 1.0),
    ("critic_beta", 0.0), ("lr", 0.0), ("sigma_half_life", -1.0), ("sigma_mode", "wild")])
def test_cli_type_and_validate_refuse_the_same_values(name, bad):
    import click
    opt = cli_option(name)
    with pytest.raises(click.BadParameter):
        opt.type.convert(str(bad), opt, None)
    with pytest.raises(ValueError, match=name):
        HDPGConfig(**{name: bad}).validate()


def test_obs_norm_every_zero_is_accepted_by_the_cli_type():
    opt = cli_option("obs_norm_every")
    assert opt.type.convert("0", opt, None) == 0


def test_int16_needs_normalize_obs():
    with pytest.raises(ValueError, match="precision='int16': int16 needs observation "
                                         "normalisation"):
        HDPGConfig(precision="int16", normalize_obs=False).validate()
    HDPGConfig(precision="int16").validate()
    cfg = HDPGConfig(normalize_obs=False).validate()  # float32 training without it is fine
    with pytest.raises(ValueError, match="^int16 needs observation normalisation"):
        cfg.check_int16()
    assert HDPGConfig().check_int16().normalize_obs


def test_progress_bar_fits_80_columns_and_starts_where_a_resume_starts(monkeypatch):
    """On an 80-column terminal every redraw fits in the line (one that wraps prints a
    new row per update); a resumed call says where it resumes and draws from there."""
    import os
    import shutil
    monkeypatch.setattr(shutil, "get_terminal_size",
                        lambda fallback=None: os.terminal_size((80, 24)))
    tty = TTY()
    stats = dict(episodes=500, mean_return_100=-1234.5, sigma=0.123)
    updates = list(range(324000, 1_000_001, 3000))
    drive(ProgressBarCallback(tty), 321000, 1_000_000, updates,
          dict(stats, eval_return=-999.9, eval_falls=3))
    text = tty.getvalue()
    assert text.startswith("resuming at 321000 of 1000000 steps\n")
    draws = [d.rstrip() for d in text.split("\n", 1)[1].replace("\x1b[?25l", "")
             .replace("\x1b[?25h", "").split("\r") if d.strip()]
    assert draws and all(len(d) <= 80 for d in draws), max(draws, key=len)
    assert "0/1000000" not in text.replace("00/1000000", "")  # never drawn from 0
    assert "ret -1234.5" in draws[-1] and "σ 0.123" in draws[-1]
    assert "eval -999.9 3 fell" in draws[-1]


def test_verbose_beside_a_progress_bar_prints_no_second_line(capsys):
    tiny_model(verbose=1).learn(400, progress_bar=True)
    assert "steps 200  updates 1" not in capsys.readouterr().out
    tiny_model(verbose=1).learn(400)
    assert "steps 200  updates 1" in capsys.readouterr().out
