"""The joint-angle model: the kinematic tree (skeleton), decomposition into base point, limb angles and
limb lengths (decomposition), the base point's smoothing (basepoint) and the limb-length solve (limbs)."""
