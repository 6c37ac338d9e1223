"""``python -m hint.eval RESULTS_JSON [--out DIR] [--no-plots]``: re-report a results.json."""

from hint.eval.report import main

raise SystemExit(main())
