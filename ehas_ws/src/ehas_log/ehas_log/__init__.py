"""MCAP logs of the EHA graph: writer, reader, recorder, player, repair, plots and analysis."""
