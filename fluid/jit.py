"""C compiler flags for the FFCx kernels of the fluid's per-step forms.

dolfinx compiles with ``-O2 -g0``; adding the reassociation of floating-point sums (and the
flags it needs: no errno from math functions, no trapping, no signed zeros) lets GCC vectorise
the quadrature and tensor loops. Measured on the lid-driven cavity (24k triangles, one fluid,
coefficients packed beforehand, best of 25, loaded 2-core machine): Jacobian 48.4 -> 33.0 ms,
residual 6.1 -> 5.3 ms; the assembled Jacobian differs by 1e-16 relative. NaN and inf still
propagate (no ``-ffinite-math-only``), so a diverging step is still detected. ``-O3`` instead of
``-O2``: the bubbling bed's Jacobian (20.7k triangles, best of 7, three rounds) 14.0-15.4 ms
against 14.6-17.0, a difference of 5e-18 relative; ``-march=native`` adds nothing, and
``-ffast-math`` (12.2-14.4 ms) would stop NaN from propagating.
"""

JIT_OPTIONS = {
    "cffi_extra_compile_args": [
        "-O3",
        "-g0",
        "-fno-math-errno",
        "-fno-trapping-math",
        "-fno-signed-zeros",
        "-fassociative-math",
    ]
}
