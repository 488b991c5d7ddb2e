"""Methods jarfix is compared with: the classic filters (filters) and the SmoothNet-architecture
refiner (smoothnet, needs torch: ``pip install jarfix[train]``)."""
