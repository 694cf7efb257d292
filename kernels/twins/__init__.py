"""NumPy twins of the Warp kernels: same file names, same maths, used by the tests as oracles."""
