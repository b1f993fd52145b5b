"""Vehicle models: data files, the generic assembler and the verification models."""
