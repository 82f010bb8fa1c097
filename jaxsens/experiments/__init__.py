"""The paper's experiments: `paper.run` reproduces its Figures 1, 3 and 4 on the VIV."""
