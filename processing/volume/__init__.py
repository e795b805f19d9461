"""Volume reconstruction of clear objects in an index-matched liquid (seed §3.6.2)."""
