"""``hdpg bench``: the table, the JSON object and bad parameters (tiny sizes: fast)."""
import json

from click.testing import CliRunner

from hdpg.cli.main import main


def test_bench_json_has_every_figure():
    r = CliRunner().invoke(main, ["bench", "--dim", "65", "--batch", "8", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["speedup_int16_vs_float32"] > 0
    for p in ("float32", "int16"):
        assert d[p]["act_us"] > 0
        assert d["cost_model"][p]["model_bytes"] > 0
    assert set(d["int16"]["kernels_ns_per_sample"]) >= {"project", "sincos", "encode",
                                                       "actor_mean", "critic_value"}
    assert d["accuracy"]["table_max_error_lsb"] <= 1.5
    assert d["accuracy"]["cos"]["max"] < 5e-3
    assert d["cost_model"]["int16"]["model_bytes"] < d["cost_model"]["float32"]["model_bytes"]


def test_bench_table_and_single_precision():
    r = CliRunner().invoke(main, ["bench", "--precision", "int16", "--dim", "17", "--batch", "4"])
    assert r.exit_code == 0, r.output
    header = r.output.splitlines()[2]
    assert "int16" in header and "float32" not in header      # only the int16 column
    assert "act, K=1" in r.output and "speedup" not in r.output
    assert "int16 vs float32" in r.output and "cost per step" in r.output
    r = CliRunner().invoke(main, ["bench", "--dim", "0"])
    assert r.exit_code == 2
