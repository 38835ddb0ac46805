"""ebcadrl: entity-based crowd navigation (EB-CADRL) on TorchRL and Hydra."""

__version__ = "0.1.0"
