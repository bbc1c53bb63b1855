"""What the slicer reports about a job rather than prints: predicted accuracy and the staircase
error, the paper's cost model, toolpath previews and the layer-thickness plot (Figure 10)."""
