# Conda environment for adapgrasp-lite. The pip section installs the package itself (with its
# book and test extras) under the same pins as constraints.txt; conda provides Python 3.11.
#   conda env create -f environment.yml && conda activate adapgrasp-lite
name: adapgrasp-lite
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -c constraints.txt
      - -e .[book,test]
