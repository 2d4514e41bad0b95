"""python -m vipopt."""

from .cli import entry

entry()
