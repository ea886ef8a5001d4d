"""Campaigns: thousands of perturbed simulated dives, on Ray, to measure robustness and
tune gains (docs/campaigns.md).

``spec`` (the campaign file), ``episodes`` (draws → scenario and simulator config),
``runners`` (the simulators an episode runs on), ``metrics`` (an episode's figures),
``engine`` (Ray), ``store`` (the Parquet table), ``report`` (summary and plots), ``tune``
(gain search with optuna), ``cli`` (``rov-hil campaign`` and ``rov-hil tune``).
"""
