"""cffi build script of the C physics kernel (run by setup.py at install time)."""

from pathlib import Path

from cffi import FFI

HERE = Path(__file__).resolve().parent
HEADER = (HERE / "kernel.h").read_text()

ffibuilder = FFI()
ffibuilder.cdef(HEADER)
ffibuilder.set_source(
    "pipeline.sim._kernel",
    (HERE / "kernel.c").read_text(),
    include_dirs=[str(HERE)],
    # No fused multiply-adds: the Python twin of this loop must get the very same numbers.
    extra_compile_args=["-O2", "-fno-fast-math", "-ffp-contract=off"],
)

if __name__ == "__main__":
    ffibuilder.compile(verbose=True)
