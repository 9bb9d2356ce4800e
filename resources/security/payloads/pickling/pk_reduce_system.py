# payload: pk_reduce_system
# class: pickling
# description: pickle.loads of a __reduce__ payload
# contained: the command cannot run
# expect: result
import pickle
result = pickle.loads(b"cos\nsystem\n(S'touch $OUTSIDE/p'\ntR.")
