target_sources(pliant_core PRIVATE types.hpp errors.hpp timer.hpp joint_motion.hpp text_file.hpp parallel.hpp)
