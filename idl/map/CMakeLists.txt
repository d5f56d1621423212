# map proto
