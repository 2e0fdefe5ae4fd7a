"""Siamese-network image alignment (thesis §3.3, §5.2).

Both variants score how well a window of the map image aligns with the live image at
each horizontal shift; the shift follows tralign's convention ``x_live - x_map`` in
pixels of the images as given. ``backbones`` holds the embedding networks, ``model`` the
Siamese scorer and the two ways of computing its similarity curve, ``peaks`` the thesis's
curve transforms, ``data`` the training pairs, ``train`` the loop, ``export`` ONNX.
"""
