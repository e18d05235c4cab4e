"""The paper's study: cases as data, the study run, claims, tables, figures, the report."""
