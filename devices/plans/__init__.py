"""Plans: typed steps (`steps`), named plans and their dry run (`library`), the runner."""
