import sys

from symcal.cli.app import main

sys.exit(main())
