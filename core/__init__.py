"""FreeMotion core: representation, data, model and generation, with no Blender dependency.

Every module in this package imports its siblings relatively, so the same files work as the
top-level ``core`` package of a checkout and as ``freemotion_blender.core`` inside the built
extension.
"""
