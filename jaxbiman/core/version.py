"""The package's version (one home: the package's ``__version__`` and the sweeps' records read
it here; pyproject.toml repeats it for the installer)."""

__version__ = "0.1.0"
