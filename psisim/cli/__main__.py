import sys

from psisim.cli import main

sys.exit(main())
