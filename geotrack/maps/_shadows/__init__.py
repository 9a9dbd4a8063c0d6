"""The maps' exact shadow method (private): shadow rasterisation, its proof, its kernels."""
