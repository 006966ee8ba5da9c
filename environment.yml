# Conda environment for topomod: `conda env create -f environment.yml`.
# The same packages and lower bounds as pyproject.toml's dependencies plus its `test` extra
# (tests/test_packaging.py checks this).  The optional `dask` extra is not listed: install it
# with `conda install -c conda-forge dask` or `pip install -e '.[dask]'` when needed.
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
  # test
  - pytest>=8.0
  - hypothesis>=6.100
  - pip
  - pip:
      - -e .
