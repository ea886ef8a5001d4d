"""Where a 30-s lockstep run spends its record: the time in the loop's flush / hand_over, the
process's and its children's CPU. ``python docs/profiles/lockstep_record.py``."""
import time, tempfile, os
from pathlib import Path
import hil_sim.demo as D
from hil_sim.scenario import load_scenario
sc = load_scenario("default")
acc = {"t": 0}
with tempfile.TemporaryDirectory() as d:
    r = D.HilRun(sc, Path(d), lockstep=True, duration_s=30.0, progress=False, can_log=False)
    rec = r.recorder
    name = "hand_over" if hasattr(rec, "hand_over") else "flush"
    f = getattr(rec, name)
    def w():
        t0 = time.perf_counter(); f(); acc["t"] += time.perf_counter() - t0
    setattr(rec, name, w)
    c0 = time.process_time(); t0 = time.perf_counter(); r.run(); wall = time.perf_counter() - t0; cpu = time.process_time() - c0
    ch = os.times()
print(f"{type(rec).__name__}: wall {wall:.2f} s, in {name} {acc['t']:.3f} s ({acc['t']/wall*100:.1f} %), this process's CPU {cpu:.2f} s, children CPU {ch.children_user + ch.children_system:.2f} s")
