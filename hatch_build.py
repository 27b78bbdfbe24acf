"""Wheel build hook: ship kernels/ and bench/ (top-level folders of the repository) inside the
package, as pyphongcl/kernels and pyphongcl/bench, without bench/results or caches.

A `sources` prefix rewrite would do the same but breaks editable installs, and `force-include`
ignores excludes. Editable installs need nothing: the repository root is on sys.path there
(dev-mode-dirs), so pyphongcl finds ../kernels and `bench` imports as a top-level package."""

from pathlib import Path

from hatchling.builders.hooks.plugin.interface import BuildHookInterface

SHIPPED = {"kernels": ("*.cl", "*.h"), "bench": ("*.py", "*.md")}
#: folders shipped with their subfolders (kernels/raster/...); bench/ keeps its top level only
RECURSIVE = {"kernels"}


class ShipFolders(BuildHookInterface):
    def initialize(self, version, build_data):
        if self.target_name != "wheel" or version == "editable":
            return
        root = Path(self.root)
        for folder, patterns in SHIPPED.items():
            for pattern in patterns:
                top = root / folder
                found = top.rglob(pattern) if folder in RECURSIVE else top.glob(pattern)
                for path in sorted(found):
                    rel = path.relative_to(top).as_posix()
                    build_data["force_include"][str(path)] = f"pyphongcl/{folder}/{rel}"
