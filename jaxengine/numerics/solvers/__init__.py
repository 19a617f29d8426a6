"""jaxengine/numerics/solvers"""
