"""Policies and their parts: backbones, encoders, ACT, Diffusion Policy, the Lightning module."""
