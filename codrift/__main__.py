import sys

from codrift.cli import main

sys.exit(main())
