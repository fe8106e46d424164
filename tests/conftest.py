import sys
from pathlib import Path

from threadpoolctl import threadpool_limits

# Test helpers (tests/_studio.py, tests/_mesh_shapes.py) import as top-level modules.
sys.path.insert(0, str(Path(__file__).resolve().parent))

# One BLAS thread in the test process. On this 2-core kind of machine the suite's heavy steps
# are single-threaded Python or already run two worker processes, and OpenBLAS's threads only
# fight them: the studio retargeting test's MeshIK solve took 39.7 s with two BLAS threads
# and 9.7 s with one under the same load (same RMSE to 1e-14).
_BLAS_THREADS = threadpool_limits(limits=1)
