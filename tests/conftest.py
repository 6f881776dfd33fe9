import os

# single-threaded BLAS: small SVDs are faster and timings steadier on 2 cores
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

# CI runs are reproducible: hypothesis draws the same examples every time there
# (local runs keep exploring new ones).
if os.environ.get("CI"):
    from hypothesis import settings

    settings.register_profile("ci", derandomize=True, print_blob=True)
    settings.load_profile("ci")
