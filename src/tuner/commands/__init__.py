"""The `tune` subcommands, one module each; each is a thin layer over one library function."""
