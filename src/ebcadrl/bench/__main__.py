"""``python -m ebcadrl.bench``."""

from ebcadrl.bench.cli import cli

cli()
