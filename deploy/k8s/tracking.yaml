apiVersion: apps/v1
kind: Deployment
metadata:
  name: tracking
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: tracking}
spec:
  replicas: 2
  strategy: {type: RollingUpdate}
  selector:
    matchLabels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: tracking}
  template:
    metadata:
      labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: tracking}
    spec:
      # the image's unprivileged user; files on the volumes belong to its group
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      # replicas spread over the machines; they share the demos through the bus (each demo is claimed once)
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: tracking}
      containers:
        - name: tracking
          image: bikvil/tracking:0.1.0
          imagePullPolicy: IfNotPresent
          securityContext:
            readOnlyRootFilesystem: true
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
          resources:
            requests: {cpu: 500m, memory: 1Gi}
            limits: {memory: 3Gi}
          args: ["python", "-m", "bikvil_tracking"]
          env:
            - {name: BIKVIL_SERVICE, value: tracking}
            - {name: BIKVIL_ZENOH_MODE, value: client}
            # the router of this node (Service with internalTrafficPolicy Local, see router.yaml)
            - {name: BIKVIL_ZENOH_CONNECT, value: "tls/bikvil-router.bikvil.svc.cluster.local:7447"}
            # TLS with mutual authentication as tracking (Secret bikvil-certs-tracking, deploy/k8s/secrets.sh)
            - {name: BIKVIL_TLS_DIR, value: /certs}
            - {name: BIKVIL_DATA_DIR, value: /data}
            - {name: BIKVIL_LOG_LEVEL, value: INFO}
            - {name: BIKVIL_TRACKING_SHARE_BY, value: demo}
          readinessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 60
            periodSeconds: 30
            timeoutSeconds: 8
            failureThreshold: 4
          volumeMounts:
            - {name: certs, mountPath: /certs, readOnly: true}
            - {name: tmp, mountPath: /tmp}
            - {name: scratch, mountPath: /data}
      volumes:
        - name: certs
          secret: {secretName: bikvil-certs-tracking, defaultMode: 0440}
        - name: tmp
          emptyDir: {medium: Memory, sizeLimit: 256Mi}
        - name: scratch
          emptyDir: {}
