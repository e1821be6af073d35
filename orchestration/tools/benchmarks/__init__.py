"""The per-FMU benchmarks (one communication step of each FMU through fmpy, of its bare core),
installed with the package so that ``pza-cosim bench`` runs from any install; the scripts in
``benchmarks/`` call them."""
