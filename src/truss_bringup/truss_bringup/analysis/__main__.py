"""``python -m truss_bringup.analysis RUN_FOLDER``: plots + JSON from a run folder's bag."""
import sys

from truss_bringup.analysis import main

sys.exit(main())
