"""The BiGRU-Attention refiner of limb-angle sequences: the network (model, torch; training only), its
numpy forward pass for inference (npmodel), windows and their merge (windows), batching of many tracks'
sequences (batching) and a track's analysis in the joint-angle model (analysis)."""
