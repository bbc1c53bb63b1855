"""adahost host side: the CLI, configuration, jobs, the daemon and its HTTP API."""
