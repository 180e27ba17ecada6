"""The loops that advance the compiled period: headless chunks, one period, real time."""
