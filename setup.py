"""The one build step pyproject.toml cannot say: the wheel carries docs/*.md as
hopftrack/docs_files/ (``hopftrack docs NAME`` prints one; the --help texts point to them).
An editable install reads docs/ from the checkout instead. Everything else is in pyproject.toml."""

import glob
import os

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildPyWithDocs(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        target = os.path.join(self.build_lib, "hopftrack", "docs_files")
        self.mkpath(target)
        for path in sorted(glob.glob(os.path.join(os.path.dirname(os.path.abspath(__file__)), "docs", "*.md"))):
            self.copy_file(path, os.path.join(target, os.path.basename(path)))


setup(cmdclass={"build_py": BuildPyWithDocs})
