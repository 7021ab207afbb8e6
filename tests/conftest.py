import os
import signal

# Tests share two cores with each other's threads: one BLAS thread keeps timings sane and results repeatable.
os.environ.setdefault("OMP_NUM_THREADS", "1")

# The interrupt tests send SIGINT to runs. A test session started in the background by a non-interactive shell (CI,
# nohup) inherits SIGINT ignored, which rap keeps ignoring on purpose (rap.util.interrupts). So the tests, and the
# CLI processes they start (which inherit the default disposition after exec), get Python's own Ctrl-C back.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# One JAX compilation cache for the whole session (this process and every CLI subprocess it starts): the tests
# build many tiny trainers of the same shapes. A fresh folder per session, so a run never depends on a cache left
# by an earlier one.
if "RAP_JAX_CACHE_DIR" not in os.environ:
    import tempfile

    os.environ["RAP_JAX_CACHE_DIR"] = tempfile.mkdtemp(prefix="rap-test-jax-cache-")

# `rap render` tests also draw in this process: without a display MuJoCo needs EGL or OSMesa, and it must be
# chosen before anything imports mujoco (rap.util.gl keeps a MUJOCO_GL the user set)
from rap.util.gl import choose_gl_backend  # noqa: E402

choose_gl_backend()
