import sys

from t2fpv_bench.cli import main

sys.exit(main())
