# The thread split of the PyTorch reference scripts in bench/, set before torch loads.
#
# Debian's torch calls OpenBLAS, whose own thread pool is sized when the library loads and which
# torch.set_num_threads does not reach; with both pools at two threads on two cores, T5 decoding
# ran 4-5x slower than on one. As `hoigpt --threads N` does (core/parallel.h), the BLAS pool gets
# the N threads of --threads, and torch's intra-op pool is left to the script (one thread there).
import os


def threads_from_argv(argv, flag="--threads", default="1"):
    for i, a in enumerate(argv):
        if a == flag and i + 1 < len(argv):
            return argv[i + 1]
        if a.startswith(flag + "="):
            return a.split("=", 1)[1]
    return default


def size_blas_pool(argv):
    """Call before importing numpy or torch."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", threads_from_argv(argv))
