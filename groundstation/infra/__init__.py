"""The infrastructure every side shares: the wire contract (protocol), the zenoh bus with its signed,
validated puts and queries (bus), and the router a station or a tank network runs (router).
"""
