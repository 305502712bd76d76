"""The MGTR model (paper Sec. III-B onwards): token encoders, local-attention encoder,
future state enhancement; the decoder joins in Sec. III-C.
"""
