"""Small helpers every layer may use (they import nothing else from rap but each other): atomic files
(`files`), the one annotated-heatmap drawer (`heatmap`), the names that files and tables share (`names`), user
errors (`errors`), progress bars that suit terminals and logs alike (`progress`), TensorBoard scalars
(`tensorboard`), Ctrl-C and SIGTERM as a request to stop (`interrupts`), and the OpenGL backend choice for
headless rendering (`gl`)."""
