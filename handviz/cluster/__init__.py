"""Batch fitting on a process pool or a Dask cluster: chunks of recordings, stitched.

One task function (:func:`~handviz.cluster.task.fit_chunk`: a frame range of a recording, a
global fit on its first frame, tracking inside) runs on every engine (:mod:`.engines`); the
driver (:func:`~handviz.cluster.driver.fit_recordings`) plans chunks with overlap, stitches them
(:mod:`.chunks`) and writes the same fit files as ``handviz fit`` does, atomically.
"""

from handviz.cluster.chunks import Chunk, plan_chunks, stitch
from handviz.cluster.task import ChunkResult, fit_chunk

__all__ = ["Chunk", "ChunkResult", "fit_chunk", "plan_chunks", "stitch"]
