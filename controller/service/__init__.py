"""The service: the fixed-rate loop, its pipeline, records and process set-up."""
