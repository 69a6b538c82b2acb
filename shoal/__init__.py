"""shoal: the `shoal` command, which puts simhub, agents, tracker and replay behind one CLI."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("shoal")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"
