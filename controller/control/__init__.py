"""Control: the laws (RAFSMC, AFSMC2, SMC, PID) and their fuzzy approximator."""
