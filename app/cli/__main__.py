"""``python -m snakevhc.app.cli``: the same as the ``snakevhc`` console script."""
import sys

from snakevhc.app.cli.main import main

sys.exit(main())
