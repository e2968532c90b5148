"""Build hook: copy the shipped data (scenes, gains, protocol spec) into the wheel.

``data/`` and ``rig/protocol/`` stay the places users edit in the repository;
a built wheel carries copies under ``magcarrier/_data/``, found by
:func:`magcarrier.resources.data_dir` when no source checkout is around.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
SHIPPED = {"scenes": ("data/scenes", "*.toml"), "gains": ("data/gains", "*.json"),
           "protocol": ("rig/protocol", "*.*"), "sweeps": ("data/sweeps", "*.toml"),
           "brightfield": ("data/brightfield", "*.*")}


class BuildPyWithData(build_py):
    """``build_py`` that also copies the shipped data into ``magcarrier/_data``."""

    def run(self) -> None:
        super().run()
        for kind, (src, pattern) in SHIPPED.items():
            dst = Path(self.build_lib) / "magcarrier" / "_data" / kind
            dst.mkdir(parents=True, exist_ok=True)
            shipped = [f for f in sorted((HERE / src).glob(pattern)) if f.is_file()]
            if not shipped:  # e.g. an sdist made without MANIFEST.in: fail, not a wheel without data
                raise FileNotFoundError(f"no {pattern} in {HERE / src}: nothing to ship as {kind}")
            for f in shipped:
                shutil.copy2(f, dst / f.name)


setup(cmdclass={"build_py": BuildPyWithData})
