"""What pyproject.toml cannot say.

* The model files live at the top of the repository (``assets/puma560.xml``,
  ``assets/scene.xml``) and a wheel carries them as the data-only package ``pumactl.assets``,
  where :func:`pumactl.model.asset_path` finds them (in a checkout or an editable install it
  finds ``assets/`` itself). Every ``pumactl`` sub-package is discovered; the replay page's
  scripts (``pumactl/web/``: vendored three.js and its licence, ``replay.js``) are package
  data of ``pumactl``. ``tests/test_packaging.py`` builds the wheel and checks all three.
* Three optional C extensions. ``pumactl.controllers.fuzzy._features``: the fuzzy engine's
  feature matrix in one call instead of ~35 NumPy calls (bit-identical; see the C file).
  ``pumactl.controllers._task_kernel``: the batched task-space laws' per-run 6×6 work (osc's
  damped ``J⁻¹·a``, the flange Jacobian, pose and twist errors, ``J̇q̇``) in one call each
  instead of NumPy's batched LAPACK and ~30 small calls (the same numbers up to round-off;
  see the C file). ``pumactl.controllers._ctc_step``: the serial loop's PD-CTC step less
  its ``mj_inverse`` in one call instead of five NumPy calls (bit-identical). All are
  compiled without fused multiply-add and without fast-math, which exactness needs. If no C
  compiler is there the build goes on without them and the engine and the laws use their
  NumPy paths (same numbers, slower); ``pumactl perf``, ``FuzzyEngine.backend`` and
  ``batched_laws.task_kernel_error()`` say which one runs.
"""

from setuptools import Extension, find_packages, setup
from setuptools.command.build_ext import build_ext


class BuildExt(build_ext):
    """Adds the flags exactness needs for the compiler actually used."""

    def build_extension(self, ext):
        if self.compiler.compiler_type == "msvc":
            ext.extra_compile_args = ["/O2", "/fp:precise"]
        else:
            # -O3 for the task-space kernel: its Jacobi SVD ~12 % faster, the same bits (no
            # flag here changes a floating-point result: IEEE operations, no contraction)
            opt = "-O3" if ext.name == "pumactl.controllers._task_kernel" else "-O2"
            ext.extra_compile_args = [opt, "-ffp-contract=off", "-fno-fast-math", "-std=c99"]
        super().build_extension(ext)


setup(
    packages=[*find_packages(include=["pumactl", "pumactl.*"]), "pumactl.assets"],
    package_dir={"pumactl.assets": "assets"},
    package_data={"pumactl.assets": ["*.xml"],
                  # the replay page's scripts: vendored three.js, its licence, the viewer
                  "pumactl": ["web/*.js", "web/*.txt"]},
    # the kernels include pumactl/controllers/_buffer.h (their shared buffer check)
    ext_modules=[Extension("pumactl.controllers.fuzzy._features",
                           ["pumactl/controllers/fuzzy/_features.c"], optional=True,
                           depends=["pumactl/controllers/_buffer.h"]),
                 Extension("pumactl.controllers._task_kernel",
                           ["pumactl/controllers/_task_kernel.c"], optional=True,
                           depends=["pumactl/controllers/_buffer.h"]),
                 Extension("pumactl.controllers._ctc_step",
                           ["pumactl/controllers/_ctc_step.c"], optional=True,
                           depends=["pumactl/controllers/_buffer.h"])],
    cmdclass={"build_ext": BuildExt},
)
