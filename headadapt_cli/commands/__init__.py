"""One module per ``headadapt`` command; each defines ``command`` (a click command)."""
