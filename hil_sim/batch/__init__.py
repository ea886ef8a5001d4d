"""The batch simulator: campaign episodes without the serial line and the CAN bus
(:mod:`hil_sim.batch.episode`), its campaign runner and its benchmark."""
