"""pyproject.toml lists every package directory it ships, and each data pattern finds files.

setuptools ships only the packages its ``packages`` list names; a directory inside one of them that holds files
(data such as ``plant/params``) but is not listed is still packed from the package data of its parent, with a
warning on every install that a later setuptools may turn into an error. Listing each such directory, with its own
package data, keeps the install quiet and the wheel's content explicit.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SKIPPED = {"__pycache__"}


def _setuptools() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]


def _directory(package: str) -> Path:
    return ROOT.joinpath(*package.split("."))


def test_listed_packages_exist() -> None:
    packages = _setuptools()["packages"]
    assert "epos" in packages and "plant" in packages  # guards the scans below against an empty list
    missing = [p for p in packages if not _directory(p).is_dir()]
    assert not missing, f"pyproject.toml lists packages with no directory: {missing}"


def test_every_subdirectory_of_a_package_is_listed() -> None:
    packages = set(_setuptools()["packages"])
    unlisted = []
    for package in sorted(packages):
        for child in sorted(_directory(package).iterdir()):
            if child.is_dir() and child.name not in SKIPPED and any(f.is_file() for f in child.rglob("*")):
                name = f"{package}.{child.name}"
                if name not in packages:
                    unlisted.append(name)
    assert not unlisted, f"directories with files inside listed packages, not listed themselves: {unlisted}"


def test_every_package_data_pattern_matches_files() -> None:
    config = _setuptools()
    packages = set(config["packages"])
    for package, patterns in config["package-data"].items():
        assert package in packages, f"package data for {package}, which is not a listed package"
        for pattern in patterns:
            found = [p for p in _directory(package).glob(pattern) if p.is_file()]
            assert found, f"package data {package}: {pattern!r} matches no file"
