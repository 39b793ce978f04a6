import sys

from groundstation.app.cli import main

sys.exit(main())
