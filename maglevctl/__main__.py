"""``python -m maglevctl``: the same command line as the ``maglevctl`` script."""

from maglevctl.cli.main import app

app(prog_name="maglevctl")
