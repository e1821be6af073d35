"""The paper's experiments: block diagrams, scenarios, reference models, metrics and presets."""
