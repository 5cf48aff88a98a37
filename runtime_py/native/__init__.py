"""Building and loading compiled code: the C runtime's CMake build (``c_build``), the
generated functions' library (``compiled``), the C controller's binding
(``c_controller``) and the board program's process (``board``)."""
