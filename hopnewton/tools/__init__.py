"""The tools above the apps: benchmark, impact sensitivity, the power floor, reproduce, fuzz and the recipe sweep."""
