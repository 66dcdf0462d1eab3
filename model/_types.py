"""Shape aliases shared by the model's modules, for jaxtyping (architecture.md, "Interfaces").

A leading `*batch` means any number of leading axes; one-word shapes carry a leading
space so jaxtyping reads them as a single named axis (`" n"`).
"""

from jaxtyping import Array, Bool, Float, Int

Scalar = Float[Array, ""]
Points3 = Float[Array, "*batch 3"]
Points2 = Float[Array, "*batch 2"]
Vertices = Float[Array, "vertices 3"]
Faces = Int[Array, "faces 3"]
Image = Float[Array, "height width"]
Mask = Bool[Array, "height width"]

__all__ = ["Scalar", "Points3", "Points2", "Vertices", "Faces", "Image", "Mask"]
