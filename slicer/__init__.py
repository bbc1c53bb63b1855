"""adahost slicer: STL to G-code, adaptively. Pure: no serial, no HTTP."""
