"""simhub.wire: the contract and the transport — keys, typed messages, schemas, Zenoh sessions, router, credentials.

It knows nothing of the physics: it imports only the model's constants (the observation
layout, the actions' CPG parameters) to say what a valid message is.
"""
