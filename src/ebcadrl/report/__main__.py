"""``python -m ebcadrl.report``."""

from ebcadrl.report.cli import cli

cli()
