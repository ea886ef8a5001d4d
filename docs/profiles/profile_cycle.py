"""cProfile of ControlService.cycle() in the lockstep harness, armed in TRACK."""
import cProfile, pstats, io
from hil_sim.harness import Harness
h = Harness(sniff=False)
h.settle(1.0); h.arm("track")
svc = h.service
h.step(400)
pr = cProfile.Profile()
orig = svc.cycle
def cyc(*a, **k):
    pr.enable()
    try:
        return orig(*a, **k)
    finally:
        pr.disable()
svc.cycle = cyc
h.step(4000)
assert svc.modes.armed
h.close()
s = io.StringIO()
ps = pstats.Stats(pr, stream=s)
ps.sort_stats("tottime").print_stats(25)
ps.sort_stats("cumulative").print_stats(25)
print(s.getvalue().replace("/work/wt/loop/", "").replace("/work/wt/loop/.venv/lib/python3.11/site-packages/", ""))
