"""Shot records: their schema, the rolling-shot scenario, launch segmentation, Deming labels."""
