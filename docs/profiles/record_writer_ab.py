"""A 1-kHz FIFO loop (sleep, then spin the last 150 µs) recording an 88-column row each cycle,
beside the thread writer and the process writer in turn (3 pairs of 6-s runs): its wake-up
lateness and record()'s cost. ``python docs/profiles/record_writer_ab.py``."""
import time, tempfile, sys, os, numpy as np
from pathlib import Path
from controller.service.records import RunRecorder, ProcessRunRecorder
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))
except OSError: pass
def run(cls, d, seconds=6.0, rate=1000.0, flush=0.1):
    rec = cls(d / f"{cls.__name__}.csv", [f"c{i}" for i in range(88)], flush_period_s=flush)
    rec.start()
    row = np.arange(88.0) * 0.1
    period = 1e9 / rate; n = int(seconds * rate); pc = time.perf_counter_ns
    late = np.empty(n); trec = np.empty(n)
    dl = pc() + period
    for k in range(n):
        while pc() < dl - 150_000: time.sleep(max(0.0, (dl - 150_000 - pc()) / 1e9))
        while pc() < dl: pass
        now = pc(); late[k] = now - dl; dl += period
        row[0] = k
        t0 = pc(); rec.record(row); trec[k] = pc() - t0
    rec.close()
    late /= 1000; trec /= 1000
    return (f"{cls.__name__:18s} lateness p99 {np.percentile(late,99):7.1f} p99.9 {np.percentile(late,99.9):7.1f} max {late.max():7.1f} >200us {int((late>200).sum()):4d} | "
            f"record p50 {np.median(trec):5.2f} p99.9 {np.percentile(trec,99.9):6.1f} max {trec.max():7.1f} us | written {rec.rows_written}")
d = Path(tempfile.mkdtemp())
for i in range(3):
    for cls in (RunRecorder, ProcessRunRecorder):
        dd = d / f"{i}{cls.__name__}"; dd.mkdir()
        print(run(cls, dd), flush=True)
