"""PyTorch training of the gating + mixture-of-experts network (run as `python -m training`).

Built on `addon.core`; never imported by the add-on's runtime path.
"""
