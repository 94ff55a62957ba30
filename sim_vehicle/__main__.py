"""``python -m sim_vehicle``: see :mod:`sim_vehicle.cli`."""

from sim_vehicle.cli import main

raise SystemExit(main())
