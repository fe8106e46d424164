from threadpoolctl import threadpool_limits

# One BLAS thread in the test process. On this 2-core kind of machine the suite's heavy steps
# are single-threaded Python or already run two worker processes, and OpenBLAS's threads only
# fight them: the studio retargeting test's MeshIK solve took 39.7 s with two BLAS threads
# and 9.7 s with one under the same load (same RMSE to 1e-14).
_BLAS_THREADS = threadpool_limits(limits=1)
