"""Headless OpenGL rendering of sun views (moderngl on EGL)."""
