"""Type stubs of ``aurora_qd._core``, the compiled half of the package (python/src/lib.rs).

Arrays cross this boundary as ``bytes`` of native-endian float64 in row-major order, with
their row counts; :mod:`aurora_qd` wraps every call in numpy. ``stubtest`` checks these
stubs against the module from ``.ci/run``.
"""

from os import PathLike
from typing import Any, Optional, final

__all__ = [
    "__version__",
    "Encoder", "Search", "check_settings", "explore", "is_complete", "reference", "run_dir",
]
__version__: str

#: A declared task: (genotype_len, gene_bounds, steps, channels, ground-truth bounds of
#: its two dimensions, fitness bounds or None).
_Declared = tuple[
    int,
    tuple[float, float],
    int,
    int,
    tuple[tuple[float, float], tuple[float, float]],
    Optional[tuple[float, float]],
]

def run_dir(
    out: str | PathLike[str],
    settings_json: Optional[str] = None,
    *,
    quiet: bool = True,
    threads: int = 0,
    force: bool = False,
    figures: bool = True,
) -> bool: ...
def check_settings(settings_json: str) -> str: ...
def reference(settings_json: str) -> bytes: ...
def is_complete(dir: str | PathLike[str]) -> bool: ...
def explore(
    dir: str | PathLike[str],
    out: Optional[str | PathLike[str]],
    force: bool,
    snapshots: Optional[int] = None,
) -> tuple[str, str]: ...

@final
class Search:
    def __new__(
        cls,
        settings_json: str,
        declared: Optional[_Declared] = None,
        reference: Optional[bytes] = None,
        threads: int = 0,
    ) -> Search: ...
    def ask(self) -> tuple[bytes, int, int]: ...
    def tell(
        self,
        sensory: bytes,
        n: int,
        ground_truth: Optional[bytes] = None,
        alive: Optional[list[bool]] = None,
        fitness: Optional[bytes] = None,
    ) -> Optional[dict[str, Any]]: ...
    def step(self) -> Optional[dict[str, Any]]: ...
    def metrics_csv(self) -> str: ...
    def record_to(self, out: str | PathLike[str], force: bool = False) -> None: ...
    def finish(self) -> str: ...
    def trainings(self) -> list[dict[str, Any]]: ...
    @property
    def generation(self) -> int: ...
    @property
    def threshold(self) -> float: ...
    @property
    def genotype_len(self) -> int: ...
    @property
    def sensory_shape(self) -> tuple[int, int]: ...
    @property
    def asked(self) -> Optional[int]: ...
    def __len__(self) -> int: ...
    def data(self) -> dict[str, Any]: ...
    def archive_csv(self) -> str: ...
    def encode(self, sensory: bytes, n: int) -> bytes: ...
    def save(self, path: str | PathLike[str], overwrite: bool = False) -> None: ...
    @staticmethod
    def load(path: str | PathLike[str], threads: int = 0) -> Search: ...

@final
class Encoder:
    @staticmethod
    def load(path: str | PathLike[str]) -> Encoder: ...
    @property
    def sensory_shape(self) -> tuple[int, int]: ...
    @property
    def latent_dim(self) -> int: ...
    def encode(self, sensory: bytes, n: int) -> bytes: ...
    def reconstruct(self, sensory: bytes, n: int) -> bytes: ...
