"""The package layout: the folders of the repository installed under one
import name, `camnet`, so camnet coexists with the unrelated PyPI packages
that install `agents` or `mesh`. pyproject.toml holds everything else.

Each folder below becomes `camnet.<folder>` with its subpackages found as
they are added (a new scenario package needs no edit here); the shipped
scenario files in configs/ travel as `camnet/configs/*.toml`.
"""

from setuptools import find_packages, setup

FOLDERS = ("agents", "mesh", "runtime", "scenarios", "vehicle_links", "world_sim")

packages = ["camnet", "camnet.configs"]
for folder in FOLDERS:
    packages += [f"camnet.{folder}", *(f"camnet.{folder}.{sub}" for sub in find_packages(folder))]

setup(
    packages=packages,
    package_dir={"camnet": "camnet", "camnet.configs": "configs", **{f"camnet.{f}": f for f in FOLDERS}},
    package_data={"camnet.configs": ["*.toml"]},
)
