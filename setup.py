"""What pyproject.toml cannot say.

* The model files live at the top of the repository (``assets/puma560.xml``,
  ``assets/scene.xml``) and a wheel carries them as the data-only package ``pumactl.assets``,
  where :func:`pumactl.model.asset_path` finds them (in a checkout or an editable install it
  finds ``assets/`` itself). Every ``pumactl`` sub-package is discovered; the replay page's
  scripts (``pumactl/web/``: vendored three.js and its licence, ``replay.js``) are package
  data of ``pumactl``. ``tests/test_packaging.py`` builds the wheel and checks all three.
* One optional C extension, ``pumactl.controllers.fuzzy._features``: the fuzzy engine's
  feature matrix in one call instead of ~35 NumPy calls (bit-identical; see the C file). It
  is compiled without fused multiply-add and without fast-math, which exactness needs. If no
  C compiler is there the build goes on without it and the engine uses its NumPy path (same
  numbers, slower); ``pumactl perf`` and ``FuzzyEngine.backend`` say which one runs.
"""

from setuptools import Extension, find_packages, setup
from setuptools.command.build_ext import build_ext


class BuildExt(build_ext):
    """Adds the flags exactness needs for the compiler actually used."""

    def build_extension(self, ext):
        if self.compiler.compiler_type == "msvc":
            ext.extra_compile_args = ["/O2", "/fp:precise"]
        else:
            ext.extra_compile_args = ["-O2", "-ffp-contract=off", "-fno-fast-math",
                                      "-std=c99"]
        super().build_extension(ext)


setup(
    packages=[*find_packages(include=["pumactl", "pumactl.*"]), "pumactl.assets"],
    package_dir={"pumactl.assets": "assets"},
    package_data={"pumactl.assets": ["*.xml"],
                  # the replay page's scripts: vendored three.js, its licence, the viewer
                  "pumactl": ["web/*.js", "web/*.txt"]},
    ext_modules=[Extension("pumactl.controllers.fuzzy._features",
                           ["pumactl/controllers/fuzzy/_features.c"], optional=True)],
    cmdclass={"build_ext": BuildExt},
)
