"""Analytical free-fall arch model (Tang, Chan & Zhu 2022) and the Beverloo slot law.

numpy only; no Warp. See docs/arch-model.md.
"""
