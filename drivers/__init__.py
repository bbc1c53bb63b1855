"""adahost printer side: the Marlin host protocol (sans-I/O), serial links, the simulator."""
