"""The script qpbenchmark runs: ``qpbenchmark src/bench/rgocp_facets.py run``.

qpbenchmark imports a test set's file as a top-level module and takes the class named after it
(``RgocpFacets``), hence the absolute import. ``python -m rgocp.bench.qpbenchmark ...`` finds
this file by itself.
"""

from rgocp.bench.qpbenchmark import RgocpFacets

__all__ = ["RgocpFacets"]
