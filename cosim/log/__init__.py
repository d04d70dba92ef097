"""The log and its views: the MCAP recorder, the step records and topics, the Foxglove scene
builders, the live view, the progress bar, the run's outputs and their recovery."""
