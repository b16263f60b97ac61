"""``python -m cglp_ros.cli``: the ``cglp`` command."""
import sys

from cglp_ros.cli import main

sys.exit(main())
