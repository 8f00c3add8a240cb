"""``python -m benchmarks.speed``: the speed benchmark's command, as ``python -m benchmarks speed``."""

import sys

from .cli import main

sys.exit(main())
