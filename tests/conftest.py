import os

# Tests share two cores with each other's threads: one torch thread keeps timings sane and results repeatable.
os.environ.setdefault("OMP_NUM_THREADS", "1")
