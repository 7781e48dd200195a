"""The networks: frame encoders, DIFP, the success field, the Reg-CFM and DDIM heads, normalisation and image preprocessing."""
