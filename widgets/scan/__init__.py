"""The guided scan tab: from mount to model on screen (issue 13)."""
