"""Multi-process harnesses: process helpers, SITL, fuzzing, soak, benchmarks."""
