"""Session recordings in MCAP: record a device's keys, read them back, replay and re-run them."""
