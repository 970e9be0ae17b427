"""Measured navigation bounds: campaign (nav estimator) -> table -> bounds file -> design-gains.

Expected numbers come from: the runner's own JSON summary of the same run (sitl.estimation's
percentiles, not sitl.campaign.stats), numpy.percentile of error samples drawn in the test
(the hand-made table and the bounds the file must hold: per mode, the largest over the
flights of each flight's percentile), the SHA-256 of the old case content (old case ids must
not change), and design-gains itself run with --kappa-deg/--chi-dps given the same numbers.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from fcu.design import nav_bounds
from fcu.mavlink.textfiles import load_yaml
from sitl.campaign import cases as cc
from sitl.campaign import report as rep
from sitl.campaign import session, stats, store
from sitl.campaign.schema import CampaignError, load_campaign
from sitl.runner import run
from tools import design_gains as dg

ROOT = Path(__file__).resolve().parents[2]

TINY_EST = """\
name: tiny-est
duration_s: 1
plant_step_ms: 1.0
designs:
  - {mode: stable, best_for_ts_ms: [10]}
ts_ms: [10]
nav: [estimator]
seeds: [1]
"""

TINY_OLD = """\
name: tiny-old
duration_s: 0.5
plant_step_ms: 1.0
designs:
  - {mode: stable, best_for_ts_ms: [10]}
ts_ms: [10, 20]
noise: [random, bias]
seeds: [1]
"""

OLD_CONTENT_KEYS = {"v", "mode", "kR", "kW", "c", "ts_us", "rotvec0", "omega0", "nav", "seed",
                    "disturbance", "law", "duration_us", "plant_step_us", "settle_fraction",
                    "vehicle"}


def _write(tmp: Path, text: str, name: str) -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def _rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as fh:
        r = csv.DictReader(fh)
        return list(r.fieldnames or []), list(r)


def _campaign(path: Path, out: Path) -> session.RunOutcome:
    return session.run_campaign(path, out, "serial", 1, None, "reference", None, None, True)


# --------------------------------------------------------------------------------------------
# The table: columns, the estimation error, old tables
# --------------------------------------------------------------------------------------------

def test_columns_keep_the_old_order_and_append_the_new() -> None:
    assert store.COLUMNS[:len(store.COLUMNS_1)] == store.COLUMNS_1
    assert store.COLUMNS_1 == cc.CASE_COLUMNS + stats.RESULT_COLUMNS
    new = store.COLUMNS[len(store.COLUMNS_1):]
    assert new[:2] == ("manoeuvre", "stand_s")
    for q in ("p50", "p95", "p99", "max"):
        assert f"est_att_{q}_deg" in new and f"est_rate_{q}_dps" in new


def test_estimator_run_gives_its_percentiles(tmp_path: Path) -> None:
    camp = load_campaign(_write(tmp_path, TINY_EST, "e.yaml"))
    (case,) = cc.generate(camp)
    assert case.nav == "estimator" and case.stand_us == 2_000_000
    res = run(case.spec(camp.vehicle))
    cols = stats.stats_of_result(res)
    est = res.summary["estimation"]  # sitl.estimation's own statistics of the run
    assert cols["est_samples"] == est["samples"] > 0
    for q in ("p50", "p95", "p99", "max"):
        assert cols[f"est_att_{q}_deg"] == pytest.approx(est["attitude_error_deg"][q], rel=1e-12)
        assert cols[f"est_rate_{q}_dps"] == pytest.approx(est["rate_error_dps"][q], rel=1e-12)
    # a run not on the estimator has none
    old = load_campaign(_write(tmp_path, TINY_OLD, "o.yaml"))
    other = run(cc.generate(old)[0].spec(camp.vehicle))
    assert all(v is None for v in stats.estimation_columns(other).values())


def test_tiny_estimator_campaign_writes_the_new_columns(tmp_path: Path) -> None:
    camp_file = _write(tmp_path, TINY_EST, "c.yaml")
    res = _campaign(camp_file, tmp_path / "out")
    assert res.status is session.Status.COMPLETE
    header, rows = _rows(res.table)
    assert tuple(header) == store.COLUMNS
    (row,) = rows
    assert row["nav"] == "estimator" and row["manoeuvre"] == "hold"
    assert float(row["stand_s"]) == 2.0
    assert row["est_samples"] != "", "the reference runner's rows lack the estimation columns"
    camp = load_campaign(camp_file)
    (case,) = cc.generate(camp)
    a = run(case.spec(camp.vehicle)).arrays
    assert int(row["est_samples"]) == len(a["est_att_err_deg"])
    for q, p in (("p50", 50), ("p95", 95), ("p99", 99), ("max", 100)):
        assert float(row[f"est_att_{q}_deg"]) == np.percentile(a["est_att_err_deg"], p)
        assert float(row[f"est_rate_{q}_dps"]) == np.percentile(a["est_rate_err_dps"], p)


def test_old_case_ids_do_not_change(tmp_path: Path) -> None:
    for case in cc.generate(load_campaign(_write(tmp_path, TINY_OLD, "o.yaml"))):
        content = case.content()
        assert set(content) == OLD_CONTENT_KEYS
        want = hashlib.sha256(json.dumps(content, sort_keys=True, separators=(",", ":"))
                              .encode()).hexdigest()[:16]
        assert case.case_id == want
    est = cc.generate(load_campaign(_write(tmp_path, TINY_EST, "e.yaml")))[0]
    assert est.content()["stand_us"] == 2_000_000


def test_an_old_partial_table_still_resumes(tmp_path: Path) -> None:
    camp_file = _write(tmp_path, TINY_OLD, "c.yaml")
    full = _campaign(camp_file, tmp_path / "full")
    assert full.status is session.Status.COMPLETE
    want = full.table.read_text()
    # the same table as the previous version wrote it: old columns only, last row missing
    header, rows = _rows(full.table)
    assert len(rows) == 4
    old_dir = tmp_path / "old"
    old_dir.mkdir()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(store.COLUMNS_1)
    for r in rows[:3]:
        w.writerow([r[k] for k in store.COLUMNS_1])
    (old_dir / "tiny-old.partial.csv").write_text(buf.getvalue())
    again = _campaign(camp_file, old_dir)
    assert again.status is session.Status.COMPLETE and again.done == 4
    assert again.table.read_text() == want


def test_schema_nav_synonym_and_manoeuvres(tmp_path: Path) -> None:
    both = TINY_EST.replace("nav: [estimator]", "nav: [estimator]\nnoise: [random]")
    with pytest.raises(CampaignError, match="synonym"):
        load_campaign(_write(tmp_path, both, "a.yaml"))
    bad = TINY_EST + "manoeuvre: [loop]\n"
    with pytest.raises(CampaignError, match="manoeuvre"):
        load_campaign(_write(tmp_path, bad, "b.yaml"))
    three = TINY_EST + "manoeuvre: [hold, stick, flip]\n"
    cs = cc.generate(load_campaign(_write(tmp_path, three, "c.yaml")))
    by = {c.manoeuvre: c for c in cs}
    assert set(by) == {"hold", "stick", "flip"}
    # stick: sitl's script (last key frame at 12 s) in 6 DOF; flip from rest, attitude only
    assert by["stick"].duration_us == 12_000_000 and by["stick"].ic == "rest"
    sp = by["stick"].spec(load_campaign(_write(tmp_path, three, "c.yaml")).vehicle)
    assert sp.altitude_hold and not sp.attitude_only
    assert by["flip"].rotvec0 == (0.0, 0.0, 0.0) and by["flip"].duration_us > 15_000_000


# --------------------------------------------------------------------------------------------
# The report: the bounds file from a hand-made table
# --------------------------------------------------------------------------------------------

HAND = """\
name: hand
duration_s: 1
plant_step_ms: 1.0
designs:
  - {mode: [stable, acrobatic], best_for_ts_ms: [10]}
ts_ms: [10]
manoeuvre: [hold, stick, flip]
nav: [estimator]
seeds: [1, 2]
"""


def _hand_table(tmp: Path) -> tuple[Path, dict[str, list[tuple[np.ndarray, np.ndarray]]]]:
    """A table of the HAND campaign's cases with made-up results and estimation errors drawn
    here; returns it and the samples of each case by mode."""
    camp = load_campaign(_write(tmp, HAND, "hand.yaml"))
    rng = np.random.default_rng(7)
    samples: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    lines = []
    for case in cc.generate(camp):
        n = int(rng.integers(200, 400))
        att = rng.gamma(2.0, 0.5 + rng.random(), n)  # deg
        rate = rng.gamma(2.0, 1.0 + rng.random(), n)  # deg/s
        samples.setdefault(case.design.mode, []).append((att, rate))
        row = case.columns() | {
            "outcome": "CONVERGED", "converged": True, "final_eR_deg": 0.1,
            "final_eW_dps": 0.1, "max_eR_deg": 45.0, "max_eW_dps": 20.0,
            "inside_fraction": 0.9, "window_max_eR_deg": 0.2, "window_max_eW_dps": 0.2,
            "window_level": 0.1, "settle_time_s": 0.5, "sim_s": 1.0, "est_samples": n}
        for q, p in (("p50", 50), ("p95", 95), ("p99", 99), ("max", 100)):
            row[f"est_att_{q}_deg"] = float(np.percentile(att, p))
            row[f"est_rate_{q}_dps"] = float(np.percentile(rate, p))
        lines.append(store.format_row(row))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerows([store.COLUMNS, *lines])
    path = tmp / "hand.csv"
    path.write_text(buf.getvalue())
    return path, samples


@pytest.fixture(scope="module")
def hand(tmp_path_factory: pytest.TempPathFactory
         ) -> tuple[Path, dict[str, list[tuple[np.ndarray, np.ndarray]]]]:
    tmp = tmp_path_factory.mktemp("hand")
    table, samples = _hand_table(tmp)
    rep.write_report(table, tmp / "report")
    return tmp / "report" / "hand-nav-bounds.yaml", samples


def test_report_writes_the_bounds_at_p99(hand) -> None:
    path, samples = hand
    data = load_yaml(path.read_text(), str(path))
    assert data["percentile"] == "p99" and data["campaign"] == "hand"
    assert set(data["modes"]) == {"stable", "acrobatic"}
    for mode, runs in samples.items():
        m = data["modes"][mode]
        assert m["cases"] == len(runs) == 6
        assert m["samples"] == sum(len(a) for a, _ in runs)
        assert m["manoeuvres"] == ["flip", "hold", "stick"]
        assert m["kappa_deg"] == max(np.percentile(a, 99) for a, _ in runs)
        assert m["chi_dps"] == max(np.percentile(r, 99) for _, r in runs)
        for q, p in (("p50", 50), ("p95", 95), ("max", 100)):
            assert m["percentiles"][q]["kappa_deg"] == max(np.percentile(a, p) for a, _ in runs)
            assert m["percentiles"][q]["chi_dps"] == max(np.percentile(r, p) for _, r in runs)
    md = (path.parent / "hand-report.md").read_text()
    assert "## Estimation error and measured navigation bounds" in md
    assert "| stable | flips | 2 |" in md and "| acrobatic | all | 6 |" in md


def test_report_at_another_percentile(tmp_path: Path) -> None:
    table, samples = _hand_table(tmp_path)
    rep.write_report(table, tmp_path / "r", nav_percentile="95")
    data = load_yaml((tmp_path / "r" / "hand-nav-bounds.yaml").read_text(), "b")
    assert data["percentile"] == "p95"
    runs = samples["stable"]
    assert data["modes"]["stable"]["kappa_deg"] == max(np.percentile(a, 95) for a, _ in runs)


def test_report_of_a_table_without_estimator_cases_writes_no_bounds(tmp_path: Path) -> None:
    res = _campaign(_write(tmp_path, TINY_OLD, "c.yaml"), tmp_path / "o")
    rep.write_report(res.table, tmp_path / "r")
    assert (tmp_path / "r" / "tiny-old-report.md").exists()
    assert not (tmp_path / "r" / "tiny-old-nav-bounds.yaml").exists()


# --------------------------------------------------------------------------------------------
# design-gains --nav-bounds
# --------------------------------------------------------------------------------------------

def _dg(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = dg.run(list(argv))
    return code, out.getvalue(), err.getvalue()


def test_design_gains_takes_the_bounds_from_the_file(hand, tmp_path: Path) -> None:
    path, samples = hand
    runs = samples["stable"]
    k = float(max(np.percentile(a, 99) for a, _ in runs))
    c = float(max(np.percentile(r, 99) for _, r in runs))
    code, out, err = _dg("--mode", "stable", "--ts-ms", "4", "--nav-bounds", str(path),
                         "--json")
    assert code == 0, err
    got = json.loads(out)
    code2, out2, err2 = _dg("--mode", "stable", "--ts-ms", "4", "--kappa-deg", repr(k),
                            "--chi-dps", repr(c), "--json")
    assert code2 == 0, err2
    ref = json.loads(out2)
    src = got.pop("nav_bounds")
    assert src["kappa_deg"]["from"] == src["chi_dps"]["from"] == "nav-bounds"
    assert src["kappa_deg"]["percentile"] == "p99" and src["kappa_deg"]["cases"] == 6
    assert ref.pop("nav_bounds")["kappa_deg"]["from"] == "--kappa-deg"
    assert got == ref
    assert got["problem"]["kappa_max_deg"] == pytest.approx(k, rel=1e-12)
    # --nav-percentile max; the explicit flag wins over the file
    code, out, _ = _dg("--mode", "stable", "--ts-ms", "4", "--nav-bounds", str(path),
                       "--nav-percentile", "max", "--kappa-deg", "0.7", "--json")
    assert code == 0
    j = json.loads(out)
    assert j["problem"]["kappa_max_deg"] == pytest.approx(0.7)
    assert j["problem"]["chi_max_dps"] == pytest.approx(max(r.max() for _, r in runs))
    assert j["nav_bounds"]["kappa_deg"]["from"] == "--kappa-deg"
    assert j["nav_bounds"]["chi_dps"]["percentile"] == "max"
    # the parameter file's header says where they came from
    pf = tmp_path / "g.params"
    code, _, err = _dg("--mode", "stable", "--ts-ms", "4", "--nav-bounds", str(path),
                       "--out", str(pf))
    assert code == 0, err
    head = [ln for ln in pf.read_text().splitlines() if ln.startswith("#")]
    assert any(f"nav bounds: {path} (campaign hand, stable mode, p99, 6 flights" in ln
               for ln in head)
    assert any("kappa from nav-bounds; chi from nav-bounds" in ln for ln in head)


def _bounds_text() -> str:
    modes = {"stable": {"cases": 3, "samples": 100, "manoeuvres": ["hold"],
                        "percentiles": {"p99": (1.5, 4.0), "max": (2.0, 6.0)}}}
    return nav_bounds.render("x", "x.csv", None, "p99", modes)


MALFORMED = [
    ("[1, 2]\n", "not a bounds file"),
    (_bounds_text().replace("kind: nav-bounds", "kind: vehicle"), "kind"),
    (_bounds_text().replace("version: 1", "version: 7"), "version"),
    (_bounds_text().replace("  stable:", "  cruise:"), "unknown flight mode"),
    (_bounds_text().replace("    kappa_deg: 1.5", "    kappa_deg: -1.5"), "kappa_deg"),
    (_bounds_text().replace("    chi_dps: 4.0", "    chi_dps: .nan"), "chi_dps"),
    (_bounds_text().replace("    kappa_deg: 1.5", "    kappa_deg: 1.25"), "differ"),
    (_bounds_text().replace("percentile: p99", "percentile: p42"), "percentile"),
    (_bounds_text().replace("    cases: 3", "    cases: zero"), "cases"),
    ("kind: [unclosed\n", "line"),
]


@pytest.mark.parametrize(("text", "needle"), MALFORMED)
def test_malformed_bounds_file_is_refused(tmp_path: Path, text: str, needle: str) -> None:
    p = tmp_path / "b.yaml"
    p.write_text(text)
    code, out, err = _dg("--mode", "stable", "--ceiling", "--nav-bounds", str(p))
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and needle in err, err


def test_bounds_file_without_the_mode_or_percentile(tmp_path: Path) -> None:
    p = tmp_path / "b.yaml"
    p.write_text(_bounds_text())
    code, _, err = _dg("--mode", "acrobatic", "--ceiling", "--nav-bounds", str(p))
    assert code == 2 and "no bounds for acrobatic mode" in err
    code, _, err = _dg("--mode", "stable", "--ceiling", "--nav-bounds", str(p),
                       "--nav-percentile", "p95")
    assert code == 2 and "has no p95" in err
    code, _, err = _dg("--mode", "stable", "--ceiling", "--nav-percentile", "p99")
    assert code == 2 and "needs --nav-bounds" in err
    code, _, err = _dg("--mode", "stable", "--ceiling", "--nav-bounds", str(tmp_path))
    assert code == 2 and "folder" in err


def test_malformed_bounds_file_as_a_process(tmp_path: Path) -> None:
    p = tmp_path / "b.yaml"
    p.write_text("kind: nav-bounds\nversion: 1\n")
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "design-gains"), "--ceiling",
                        "--nav-bounds", str(p)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1 and "campaign" in r.stderr
