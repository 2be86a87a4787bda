"""`r1det bench bus` runs its two processes and reports every measure (speed itself is not asserted)."""
import json
import subprocess
import sys


def test_bench_bus_small_run_reports_all_measures(tmp_path):
    out = tmp_path / "bus.json"
    proc = subprocess.run([sys.executable, "-m", "r1det", "bench", "bus", "--images", "60", "--small", "40",
                           "--latency-images", "10", "--rpc", "20", "--json", str(out)],
                          capture_output=True, text=True, timeout=240)
    assert "640x480 RGB images/s" in proc.stdout and "RPC round trip p50 (ms)" in proc.stdout, proc.stderr
    res = json.loads(out.read_text())
    # the exit code says whether every target was met (a loaded machine may miss one: 1, not a crash)
    assert proc.returncode == (0 if all(res["targets"].values()) else 1), (proc.returncode, res["targets"], proc.stderr)
    assert "targets: " + ", ".join(f"{k} {'PASS' if v else 'FAIL'}" for k, v in res["targets"].items()) in proc.stdout
    ips = res["images_per_s"]
    assert ips["received_raw"] == ips["received_r1det"] == ips["sent"] == 60  # FIFO: nothing lost
    assert ips["raw"] > 0 and ips["r1det"] > 0
    for section in ("small_latency_ms", "image_latency_ms", "rpc_ms"):
        assert all(v > 0 for v in res[section].values()), res[section]
