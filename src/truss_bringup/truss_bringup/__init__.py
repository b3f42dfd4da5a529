"""trussbot system tools: demo, collective bring-up, recorder and bag I/O, run analysis, Rerun."""
