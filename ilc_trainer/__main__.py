"""``python -m ilc_trainer``: see :mod:`ilc_trainer.cli`."""

import sys

from ilc_trainer.cli import main

sys.exit(main())
