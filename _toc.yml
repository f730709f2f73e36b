# Table of contents, in reading order. Engineers add their own chapter entries
# (notebooks/NN_name) in number order, above `book/references`, which stays last. The
# reproduction report comes after chapter 11: it uses the terms the chapters define.
# Paths are relative to the book root; notebooks/ entries are the executed copies
# that `scripts/book` stages from build/notebooks/.
format: jb-book
root: book/intro
chapters:
  - file: book/how_to_run
  - file: notebooks/01_grasp_representation
  - file: notebooks/02_judging_a_grasp
  - file: notebooks/03_dataset
  - file: notebooks/04_matching
  - file: notebooks/05_grasp_noise_queries
  - file: notebooks/06_losses
  - file: notebooks/07_adapgraspnet
  - file: notebooks/08_reproducing_tables
  - file: notebooks/09_pixels_to_grasp
  - file: notebooks/10_fragile_objects
  - file: notebooks/11_safety_in_clutter
  - file: notebooks/12_reproduction_report
  - file: book/references
