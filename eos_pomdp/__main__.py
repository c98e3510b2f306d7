"""``python -m eos_pomdp``: the same as ``eos-pomdp``."""

import sys

from eos_pomdp.cli.main import main

sys.exit(main())
