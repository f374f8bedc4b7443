"""``python -m worker``: run one worker process (same as ``struct2hair worker``)."""

import sys

from .runner import main

sys.exit(main())
