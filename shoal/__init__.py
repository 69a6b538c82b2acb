"""shoal: the `shoal` command, which puts simhub, agents, tracker and replay behind one CLI."""

import simhub.determinism  # noqa: F401 - first: numpy's AVX-512 kernels off before numpy is imported

# isort: split

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("shoal")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"
