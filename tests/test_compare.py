"""baselines.compare with the analytic policies: outcome-led tables and valid JSON."""

import json

import pytest

from baselines import compare


def test_compare_analytic_policies_writes_valid_json_and_leads_with_outcomes(tmp_path, capsys):
    out = tmp_path / "cmp"
    pytest.importorskip("matplotlib")
    rc = compare.main(["--policies", "reference", "pd_ff", "computed_torque", "zero", "--seeds", "2",
                       "--episode-seconds", "1.0", "--n-robots", "6", "--out", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    for name in ("comparison.json", "comparison.md", "metrics.png", "tracking_error.png", "formations.png"):
        assert (out / name).exists() and str(out / name) in printed

    def no_constants(c):
        raise AssertionError(f"{c} in comparison.json")

    data = json.loads((out / "comparison.json").read_text(), parse_constant=no_constants)
    assert list(data["policies"]) == ["reference (paper's PD)", "pd_ff", "computed_torque", "zero"]
    zero = data["policies"]["zero"]["metrics"]
    # the do-nothing floor never settles: undefined on every seed is null, with n = 0
    assert zero["convergence_time"] == {"mean": None, "ci95": None, "n": 0, "values": [None, None]}
    assert zero["effort"]["values"] == [0.0, 0.0]
    for m in data["policies"].values():
        for key in ("edge_fraction_within_10pct", "collisions", "slip_fraction", "tracking_rmse_speed"):
            assert len(m["metrics"][key]["values"]) == 2
    md = (out / "comparison.md").read_text()
    assert md.index("**Outcomes**") < md.index("edges within 10 %") < md.index("**Diagnostics**") \
        < md.index("tracking RMSE")


def test_compare_refuses_bad_numbers_and_names(tmp_path, capsys):
    for argv, name in [(["--seeds", "0"], "--seeds"), (["--episode-seconds", "nan"], "--episode-seconds"),
                       (["--n-robots", "-1"], "--n-robots")]:
        with pytest.raises(SystemExit):
            compare.main(["--policies", "reference", *argv, "--out", str(tmp_path / "x")])
        assert name in capsys.readouterr().err
    assert compare.main(["--policies", "pdq", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "no such model file" in err and "computed_torque" in err
    assert not (tmp_path / "x").exists()
