import sys

from safedec_env.cli import main

sys.exit(main())
