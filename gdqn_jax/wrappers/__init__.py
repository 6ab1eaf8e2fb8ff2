"""The faces on the env core: Gymnasium's single and vector envs (`gym`, `gym_goal`,
`gym_vector`), the gymnax-style view (`gymnax_view`) and the host-side drawing (`render`). The
package top level (`gdqn_jax.register_envs`) registers the Gymnasium ids."""
