import os
import sys

from coupler.cli import main
from coupler.results import abandoned_files

code = main()
if abandoned_files():  # a full disk left a results file open: HDF5 must not try to close it at exit
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
sys.exit(code)
