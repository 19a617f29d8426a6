"""jaxengine/physics"""
