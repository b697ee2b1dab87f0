"""Input and output: MCAP logs, figures, the HTML report, readers for recorded datasets."""
