import os

# single-threaded BLAS: small SVDs are faster and timings steadier on 2 cores
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
