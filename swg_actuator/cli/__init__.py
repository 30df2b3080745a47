"""Command-line tools: demo, analyze_bag, sweep, preset generation."""
