"""Build hook: the bus definition ``dbc/*.dbc`` ships inside the package as ``gateway/dbc/``.

The DBC has one home in the repository, ``dbc/`` at the top (where the README, cantools and
the rig's tools point). ``build_py`` adds it to the package data of the built package, so a
wheel has ``gateway/dbc/hil_fdi.dbc`` for :func:`gateway.bus.codec.default_dbc_path`, and the
same list puts ``dbc/`` into the sdist, so a wheel built from the sdist has it too. Nothing is
copied into the source tree. Everything else about the package is in ``pyproject.toml``.
"""

from __future__ import annotations

import os
from glob import glob

from setuptools import setup
from setuptools.command.build_py import build_py

DBC_SOURCE = "dbc"  # relative to the project root, where setuptools runs the build
DBC_TARGET = ("gateway", "dbc")

DataFiles = list[tuple[str, str, str, list[str]]]


class BuildPyWithDbc(build_py):
    """``build_py`` whose package data also has ``dbc/*.dbc``, placed in ``gateway/dbc/``.

    setuptools computes the package data list once (``data_files``) and uses it to copy the
    files into the build (wheel), to list them for the sdist and for an editable install's
    mapping; the DBC entry is added to that list, in both of the methods that make it.
    """

    def _dbc_data_files(self) -> DataFiles:
        names = sorted(os.path.basename(p) for p in glob(os.path.join(DBC_SOURCE, "*.dbc")))
        if not names:
            raise FileNotFoundError(
                f"{os.path.abspath(DBC_SOURCE)}: expected the bus definition (*.dbc), found none"
            )
        build_dir = os.path.join(self.build_lib, *DBC_TARGET)
        return [(".".join(DBC_TARGET), DBC_SOURCE, build_dir, names)]

    def _get_data_files(self) -> DataFiles:
        return [*super()._get_data_files(), *self._dbc_data_files()]

    def get_data_files_without_manifest(self) -> DataFiles:
        return [*super().get_data_files_without_manifest(), *self._dbc_data_files()]

    def run(self) -> None:
        super().run()
        if self.editable_mode:
            return  # an editable install reads dbc/ in the checkout
        for _, _, build_dir, names in self._dbc_data_files():
            for name in names:
                # A setuptools whose build_py no longer reads these methods must not make a
                # wheel without its DBC.
                if not os.path.isfile(os.path.join(build_dir, name)):
                    raise FileNotFoundError(f"{build_dir}: {name} was not copied into the build")


setup(cmdclass={"build_py": BuildPyWithDbc})
