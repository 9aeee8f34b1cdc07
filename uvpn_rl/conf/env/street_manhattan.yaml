# Street views of Manhattan (momepy's OSMnx street graph, 46 intersections: about 830 views 10 m apart), state
# observations that hold no coordinate (what the agent sees around it); the [street] extra. Tuned settings:
# preset/street_manhattan.yaml.
kind: street
city: manhattan
step_size: 10.0   # metres between views (StreetLearn's panoramas are about 10 m apart)
max_steps: 50     # collection episodes: short, so that starts (uniform over the views) cover the map
