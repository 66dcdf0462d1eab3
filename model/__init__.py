"""The branching hair-bundle model of Ishizuka (2010), in pure JAX (model.md; architecture.md).

Parameters → mesh → (with `model._camera` and `model._raster`) a soft silhouette image.
No files, OpenCV, GL or NumPy side effects here; `fit` converts at the boundary.
"""

from model._bspline import basis, basis_derivative, evaluate, evaluate_derivative
from model._bundle import Pose, Shape, Topology, check_pose
from model._camera import (
    AbstractCamera,
    OrthographicCamera,
    PerspectiveCamera,
    from_matrix,
    project,
)
from model._frames import guide_frames
from model._keyframes import interpolate_pose, stack_poses
from model._mesh import (
    build_mesh,
    mesh_faces,
    mesh_function,
    mesh_parts,
    taper,
    vertex_count,
    vertex_normals,
)
from model._raster import (
    SilhouetteResult,
    SilhouetteSettings,
    pairs_needed,
    sigma_schedule,
    soft_silhouette,
    soft_silhouette_auto,
)
from model._split import Chord, child_slices, section_polygon

__all__ = [
    "AbstractCamera",
    "Chord",
    "OrthographicCamera",
    "PerspectiveCamera",
    "Pose",
    "Shape",
    "SilhouetteResult",
    "SilhouetteSettings",
    "Topology",
    "basis",
    "basis_derivative",
    "build_mesh",
    "check_pose",
    "child_slices",
    "evaluate",
    "evaluate_derivative",
    "from_matrix",
    "guide_frames",
    "interpolate_pose",
    "mesh_faces",
    "mesh_function",
    "mesh_parts",
    "pairs_needed",
    "project",
    "section_polygon",
    "sigma_schedule",
    "soft_silhouette",
    "soft_silhouette_auto",
    "stack_poses",
    "taper",
    "vertex_count",
    "vertex_normals",
]
