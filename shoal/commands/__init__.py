"""The `shoal` subcommands by area: each module adds its parsers and runs its commands by calling a package."""
