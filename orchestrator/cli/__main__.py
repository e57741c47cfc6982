"""`python -m orchestrator.cli ...`: the same as the `gazelab` command."""
import sys

from orchestrator.cli import main

sys.exit(main())
