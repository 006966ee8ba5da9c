# Conda environment for topomod: `conda env create -f environment.yml`.
# The same packages and lower bounds as pyproject.toml's dependencies plus its `test` extra
# (tests/test_packaging.py checks this).  The optional `dask` extra is listed because the `test`
# extra has it too: pip's dask[distributed] is conda-forge's dask (a metapackage that already
# pulls in distributed) plus distributed, named with the same bound.
name: topomod
channels:
  - conda-forge
dependencies:
  - python=3.11
  # runtime
  - numpy>=2.0
  - scipy>=1.15
  - pandas>=2.2.2
  - matplotlib>=3.9
  - emcee>=3.1
  - nlopt>=2.8
  - h5py>=3.11
  - tqdm>=4.66
  - numba>=0.60
  - corner>=2.2
  # test
  - pytest>=8.0
  - pytest-xdist>=3.5
  - hypothesis>=6.100
  - dask>=2024.8
  - distributed>=2024.8
  - pip
  - pip:
      - -e .
