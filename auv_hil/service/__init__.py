"""Service plumbing: run-time helpers, config files, flags, sd_notify, deployment."""
