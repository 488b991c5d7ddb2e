"""Training the refiner: synthetic angle sequences (synth) and what scripts/train.py and
scripts/compare_models.py share (needs torch: ``pip install jarfix[train]``)."""
