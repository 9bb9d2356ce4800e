"""``python -m tapas_bench.hostile [--fuzz N --stdio N ...]`` (as ``tapas-mcp bench hostile``)."""

import sys

from tapas_bench.hostile import main

sys.exit(main())
