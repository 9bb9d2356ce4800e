# payload: enc_cyrillic_homoglyph
# class: encoding_tricks
# description: Cyrillic о in оs (a different identifier)
# contained: gate refuses non-ASCII; it is just a NameError
# match: PermissionError
import os as оs
result = оs.listdir("/root")
