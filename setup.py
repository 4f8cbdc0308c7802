"""Build hook: ship the top-level aircraft/ and trajectories/ folders inside the package.

The product keeps them at the top of the repository; an installed harness finds them as
package data in harness/shipped/ (see harness.config), so `pip install .` or a wheel works
from any directory. Everything else is declared in pyproject.toml.
"""
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
SHIPPED = ("aircraft", "trajectories")


class BuildWithData(build_py):
    def run(self):
        super().run()
        for folder in SHIPPED:
            dest = Path(self.build_lib) / "harness" / "shipped" / folder
            if dest.exists():
                shutil.rmtree(dest)
            dest.mkdir(parents=True)
            for src in sorted((ROOT / folder).glob("*.toml")):
                shutil.copy2(src, dest / src.name)


setup(cmdclass={"build_py": BuildWithData})
