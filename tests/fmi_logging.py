"""FMI callbacks that collect an FMU's log messages, for the tests of both builds."""

from fmpy.fmi2 import defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE


def logging_callbacks(messages: list):
    """fmi2CallbackFunctions whose logger appends ``(status, message)`` to ``messages``.

    Keep the returned structure alive while the FMU may log (it holds the ctypes callback).
    """
    def log(env, instance, status, category, message):
        messages.append((int(status), message.decode()))

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    cb.allocateMemory = defaultCallbacks.allocateMemory
    cb.freeMemory = defaultCallbacks.freeMemory
    return cb
