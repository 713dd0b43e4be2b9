"""What the experiments print and draw alike: summaries, plot style, leaderboard Markdown."""
