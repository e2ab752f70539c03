"""Device emulators behind real pseudo-terminals, for tests and dry runs."""
