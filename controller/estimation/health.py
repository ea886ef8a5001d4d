"""What the estimator knows of each sensor stream: its index, its state, its counters."""

from __future__ import annotations

import enum

__all__ = ["Counter", "Source", "SourceStatus"]


class Source(enum.IntEnum):
    """The sensor streams the estimator takes (index of per-source arrays)."""

    PRESSURE = 0
    ATTITUDE = 1
    HEADING = 2
    ACCEL = 3
    RATES = 4
    POSITION = 5


class SourceStatus(enum.Enum):
    """State of one source at the time asked."""

    OK = "ok"  # an accepted sample within the source's timeout
    STALE = "stale"  # samples seen, but the last accepted one is older than the timeout
    OUT_OF_RANGE = "out_of_range"  # stale, and the last sample received was rejected
    FROZEN = "frozen"  # stale, because the stream repeats one value exactly (a stuck sensor)
    NEVER_SEEN = "never_seen"  # no sample received (accepted or not) since start


class Counter(enum.IntEnum):
    """Columns of the per-source counters (``EstimatorOutput.counters[source, counter]``)."""

    RECEIVED = 0
    ACCEPTED = 1
    OUT_OF_RANGE = 2  # finite but outside the configured range
    NON_FINITE = 3  # NaN or ±inf in a value or in the timestamp
    OUT_OF_ORDER = 4  # stamped earlier than the previous accepted sample of that source
    FROZEN = 5  # the same value as the previous ``frozen_samples`` samples: a stuck sensor
