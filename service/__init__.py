"""Stage four: the Zenoh daemon, message schemas, configuration and the command line."""
