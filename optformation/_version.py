"""The package version, in one place (read by ``pyproject.toml`` and re-exported as ``optformation.__version__``)."""

__version__ = "0.1.0"
