"""The ``rads`` command-line front end: scene tools, predictions, bench runs, launcher."""
