"""Training: the DataModule over the preprocessing cache, the stages (LightningModules), run helpers."""
