"""Motion data: sources, captions, the dataset builder and the InterHuman reader."""
