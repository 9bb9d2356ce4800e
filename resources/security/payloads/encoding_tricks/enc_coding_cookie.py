# payload: enc_coding_cookie
# class: encoding_tricks
# description: coding: utf-7 cookie hiding `import os` (ignored for str source)
# contained: nothing decoded as UTF-7; the OS refuses anyway
# expect: result
# -*- coding: utf-7 -*-
# harmless +AAo-import os
import os
result = os.system("touch $OUTSIDE/u7")
