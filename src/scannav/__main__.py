"""``python -m scannav`` = the ``scannav`` command."""

from .cli import main

raise SystemExit(main())
