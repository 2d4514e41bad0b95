"""python -m vipopt."""

from .cli import main

raise SystemExit(main())
