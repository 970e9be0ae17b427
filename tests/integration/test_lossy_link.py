"""Over a lossy link the plant keeps the fcu out of its failsafe, and when the fcu fails safe
anyway the run says so (outcome FAILSAFE, exit 3). Real fcu and sitl processes.

Also here: the reply timer's rule (sitl.bridge.ReplyTimer) and the fcu's stderr rate limit
(fcu.report.Reporter), which these runs lean on.
"""

from __future__ import annotations

import json
import re
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest

from fcu.report import WARNING, Reporter
from fcu.vehicle import thesis_vehicle
from sitl import scenarios
from sitl.bridge import MIN_REPLY_TIMEOUT_S, RESENDS_PER_FAILSAFE, ReplyTimer
from tests.support import ENV, PY, fcu, process

DOCUMENTED = ["--loss", "10", "--delay-ms", "2", "--jitter-ms", "1"]


def sitl_spawned(tmp: Path, *args: str, timeout_s: float = 120.0
                 ) -> tuple[subprocess.CompletedProcess[str], dict[str, Any], float]:
    t0 = time.monotonic()
    r = subprocess.run([PY, "-m", "sitl", "run", "stabilize", "--spawn-fcu", "--json",
                        "--quiet", *args], capture_output=True, text=True, timeout=timeout_s,
                       env=ENV, cwd=tmp)
    wall = time.monotonic() - t0
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    return r, (json.loads(lines[-1]) if lines else {}), wall


def test_documented_impairments_fly_to_the_end(tmp_path: Path) -> None:
    """10 % loss each way, 2 ms delay, 1 ms jitter, default flags: armed throughout, the
    same flight as in-process (lockstep), in bounded wall time. (Before: the 0.5 s reply
    timeout let two lost datagrams outlast FCU_FS_MS, the fcu disarmed at t = 0.006 s and the
    plant flew an unpowered vehicle for 1 s in 132 wall s, exit 0.)"""
    r, out, wall = sitl_spawned(tmp_path, *DOCUMENTED, "--duration", "1.5", "--seed", "1")
    assert r.returncode == 0, r.stderr[-3000:]
    assert out["outcome"] in ("CONVERGED", "BOUNDED") and out["failsafe"] is None
    link = out["link"]
    assert link["disarmed_replies"] == 0 and link["sensor_messages"] == 1500
    assert link["impaired"]["out_lost"] > 0 and link["impaired"]["in_lost"] > 0
    assert link["resends"] > 0 and link["keepalives"] > 0  # the impairments acted
    assert link["fcu_fs_ms"] == 1000 and link["fcu_fs_source"] == "fcu"
    assert link["reply_timeout"] == "auto"
    assert MIN_REPLY_TIMEOUT_S * 1e3 <= link["reply_timeout_ms"] <= 1000 / RESENDS_PER_FAILSAFE
    assert link["longest_reply_gap_ms"] < 1000  # the fcu never saw FCU_FS_MS of silence
    assert out["fcu"]["counters"]["failsafes"] == 0 and out["fcu"]["counters"]["arms"] == 1
    ref = scenarios.get("stabilize").run(scenarios.Options(
        vehicle=thesis_vehicle(), seed=1, duration_s=1.5)).to_json()
    assert out["final_eR_deg"] == pytest.approx(ref["final_eR_deg"], rel=2e-3, abs=2e-4)
    assert out["outcome"] == ref["outcome"]
    assert wall < 90, wall
    # the fcu's stderr stays bounded: per key at most 5 lines a second, with counts
    fcu_lines = [ln for ln in r.stderr.splitlines() if ln.startswith("fcu: [WARNING]")]
    assert len(fcu_lines) <= 30 * (wall + 1)


def test_outage_longer_than_the_failsafe_is_a_failsafe(tmp_path: Path) -> None:
    """1.5 s without a datagram either way (> FCU_FS_MS 1000 ms): the fcu fails safe; the
    run stops there with outcome FAILSAFE, says when and why, and sitl exits 3."""
    r, out, _ = sitl_spawned(tmp_path, "--outage", "0.02,1.5", "--duration", "1")
    assert r.returncode == 3, r.stderr[-3000:]
    assert out["outcome"] == "FAILSAFE" and "FAILSAFE" in out["stop_reason"]
    fs = out["failsafe"]
    assert fs["cause"] == "sensor-loss failsafe" and fs["fcu_failsafes"] == 1
    assert fs["longest_reply_gap_ms"] >= 1000 and fs["fcu_fs_ms"] == 1000
    assert 0 < fs["t_s"] < 1.0 and out["sim_seconds"] < 1.0  # stopped there
    assert out["link"]["impaired"]["out_outage"] > 0
    assert out["link"]["max_resends_one_sample"] < 200  # bounded (backed off)
    assert "FAILSAFE" in r.stderr and "Traceback" not in r.stderr


def test_the_plant_follows_the_fcus_own_failsafe_timeout(tmp_path: Path) -> None:
    """An fcu with FCU_FS_MS 300 (its parameter file; the plant does not upload it): the plant
    reads it and keeps its reply timeout to a tenth of it; the lossy run flies armed. (300 ms,
    not less: the fcu's failsafe counts wall time, and a loaded 2-core machine has kept a
    process off its core for more than 100 ms.)"""
    (tmp_path / "fs.parm").write_text("FCU_FS_MS,300\n")
    with fcu(tmp_path, "--params", str(tmp_path / "fs.parm"), store=False) as (proc, ports):
        with process(["-m", "sitl", "run", "stabilize", "--udp", f"127.0.0.1:{ports.sim}",
                      *DOCUMENTED, "--duration", "0.5", "--json", "--quiet"], tmp_path,
                     "sitl") as p:
            p.wait(120)
        assert p.returncode == 0, p.stderr[-3000:]
        assert proc.stop() == 0
        assert proc.summary()["counters"]["failsafes"] == 0
    link = p.summary()["link"]
    assert link["fcu_fs_ms"] == 300 and link["fcu_fs_source"] == "fcu"
    assert link["reply_timeout_ms"] <= 300 / RESENDS_PER_FAILSAFE + 1e-9
    assert link["disarmed_replies"] == 0


def test_reply_timer_rule() -> None:
    t = ReplyTimer(1000.0, 0.005)
    assert MIN_REPLY_TIMEOUT_S <= t.timeout_s <= 0.1
    for _ in range(200):
        t.observe(0.003)
    assert t.timeout_s == pytest.approx(MIN_REPLY_TIMEOUT_S)  # fast replies: the floor
    for _ in range(200):
        t.observe(0.5)
    assert t.timeout_s == pytest.approx(0.1)  # slow replies: capped at FCU_FS_MS / 10
    assert t.warnings()  # 0.5 s round trips leave no room under 1000 ms
    assert t.backoff(0.5, 0.1) == t.timeout_s  # within FCU_FS_MS: the timeout
    assert t.backoff(1.2, 0.1) == pytest.approx(0.2) and t.backoff(5.0, 0.4) == 0.5
    fixed = ReplyTimer(1000.0, 0.002, fixed_s=0.5)
    assert fixed.timeout_s == 0.5 and any("--reply-timeout" in w for w in fixed.warnings())
    assert ReplyTimer(1000.0, 0.002, fixed_s=0.02).warnings() == []


def test_fcu_stderr_is_rate_limited_with_counts() -> None:
    lines: list[str] = []
    rep = Reporter(sink=lines.extend, log_window_s=0.2, log_burst=3)
    for i in range(50):  # one kind of warning, its numbers differing
        rep.event(WARNING, f"HIL_SENSOR time_usec {i * 1000} repeated: answered, not used")
    rep.event(WARNING, "another kind")
    time.sleep(0.25)
    rep.event(WARNING, "HIL_SENSOR time_usec 99 repeated: answered, not used")
    rep.close()
    text = "".join(lines)
    assert text.count("repeated") == 3 + 1 + 1  # the burst, the summary, the next window's
    assert re.search(r"\(47 more suppressed", text), text
    assert "another kind" in text and rep.log_suppressed == 47
    assert len(rep.history) == 52 and len(rep.statustexts) == 52  # STATUSTEXTs unchanged
