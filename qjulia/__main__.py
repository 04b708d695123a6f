"""``python -m qjulia``: the command line."""
from .cli.main import command

command()
