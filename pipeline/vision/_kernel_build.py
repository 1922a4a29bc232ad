"""cffi build script of the C vision kernel (run by setup.py at install time)."""

from pathlib import Path

from cffi import FFI

HERE = Path(__file__).resolve().parent
# cffi's cdef takes no preprocessor includes: the declarations without the #include.
HEADER = "\n".join(
    line for line in (HERE / "kernel.h").read_text().splitlines() if not line.startswith("#include")
)

ffibuilder = FFI()
ffibuilder.cdef(HEADER)
ffibuilder.set_source(
    "pipeline.vision._kernel",
    (HERE / "kernel.c").read_text(),
    include_dirs=[str(HERE)],
    # No fused multiply-adds: the float32 results must be numpy's, operation by operation.
    extra_compile_args=["-O3", "-ffp-contract=off"],
)

if __name__ == "__main__":
    ffibuilder.compile(verbose=True)
