"""`make bench`: run every bench/bench_*.py in turn (each prints its figures next to the seed's method measured
in the same run), in a ROS_DOMAIN_ID of its own with LOCALHOST discovery. `make bench BENCH=vision` runs the
ones whose name contains 'vision'. The 10-minute soak test is separate: `make soak` (bench/soak.py)."""
import os
import subprocess
import sys
import time
from pathlib import Path

root = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(root / "ctr_common"))
from ctr_common.testing import isolate_session  # noqa: E402

isolate_session()
select = os.environ.get("BENCH", "")
scripts = sorted(p for p in (root / "bench").glob("bench_*.py") if select in p.stem)
failed = []
for p in scripts:
    print(f"\n===== {p.name} " + "=" * max(0, 60 - len(p.name)), flush=True)
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, str(p)], cwd=root)
    print(f"----- {p.name}: {'ok' if r.returncode == 0 else f'FAILED (exit {r.returncode})'} "
          f"in {time.monotonic() - t0:.1f} s", flush=True)
    if r.returncode:
        failed.append(p.name)
print(f"\n{len(scripts) - len(failed)} of {len(scripts)} benchmarks ran" + (f"; failed: {failed}" if failed else ""))
sys.exit(1 if failed else 0)
