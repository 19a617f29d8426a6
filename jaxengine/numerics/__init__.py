"""jaxengine/numerics"""
