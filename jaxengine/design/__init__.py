"""jaxengine/design"""
