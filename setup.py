"""The one compiled piece of amtlog: the joint estimator's per-start-up fit (amtlog/_jointfit.c).

It is optional: when no C compiler is at hand the install still succeeds, and amtlog runs the
same fit in numpy (slower; docs/performance.md).  Everything else is in pyproject.toml.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "amtlog._jointfit",
            ["amtlog/_jointfit.c"],
            # no fused multiply-add: the same arithmetic as numpy, operation by operation
            extra_compile_args=["-O2", "-ffp-contract=off"],
            optional=True,
        )
    ]
)
